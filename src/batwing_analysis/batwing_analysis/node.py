"""analysis_node: low-pass series, return maps and rig-against-twin comparison, live.

Subscriptions are drained by a worker thread of the node's own (``take_message`` on each
subscription, every ``intake_period_s``), not by the executor: a message then costs the
taking plus its share of one batched numpy pass, instead of an executor callback each
(see the throughput note). The executor only runs the diagnostics timer, so no callback ever
blocks. Outputs are published from the worker thread.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, ParamSpec, declare_parameters
from batwing_common.qos import SAMPLES, STATUS
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from batwing_msgs.msg import CycleComparison, MotorCurrents, ReturnMap

from batwing_analysis.conversions import (comparison_message, currents_arrays,
                                          lowpass_message, return_map_message)
from batwing_analysis.errors import AnalysisError
from batwing_analysis.pipeline import MOTORS, AnalysisConfig, SignalAnalysis, SourceAnalysis
from batwing_analysis.return_map import CycleComparator

SOURCES = ('rig', 'twin')
#: Topics, relative to the node's namespace (``batwing``: the launch file, batwing-run); another
#: input or output is a remap (``-r motor_currents:=/elsewhere``), not a parameter.
INPUT_TOPICS = {'rig': 'motor_currents', 'twin': 'sim/motor_currents'}
JOINT_STATES_TOPIC = 'sim/joint_states'     # read only when joint_signals is not empty
LOWPASS_TOPICS = {s: f'analysis/lowpass/{s}' for s in SOURCES}   # inputs, analysis low-pass
RETURN_MAP_TOPIC = 'analysis/return_map'    # a ReturnMap each time a signal has a new peak
COMPARISON_TOPIC = 'analysis/comparison'    # a CycleComparison per twin cycle
#: SAMPLES with a deeper local history: 2 s at 1 kHz rides out a stalled worker thread
#: (history depth is local to the subscriber and does not affect QoS compatibility).
INTAKE_QOS = QoSProfile(history=SAMPLES.history, depth=2000, reliability=SAMPLES.reliability,
                        durability=SAMPLES.durability)
#: STATUS with a deeper history, so that a burst of peaks never overwrites an undelivered map.
RESULTS_QOS = QoSProfile(history=STATUS.history, depth=100, reliability=STATUS.reliability,
                         durability=STATUS.durability)
SPECS = (
    ParamSpec('joint_signals', '',
              'comma-separated joint names of the twin analysed as signals "twin/<joint>" '
              '(Poincare section of the twin); empty: none'),
    ParamSpec('sample_rate_hz', 500.0, 'nominal sample rate of the inputs [Hz]', 1.0, 100000.0),
    ParamSpec('cutoff_hz', 20.0, 'analysis low-pass -3 dB cutoff [Hz], below Nyquist', 0.001,
              50000.0),
    ParamSpec('filter_order', 4, 'analysis low-pass Butterworth order', 1, 12),
    ParamSpec('current_prominence_a', 0.02, 'minimum peak prominence of currents [A]', 1e-9,
              1000.0),
    ParamSpec('angle_prominence_rad', 0.05, 'minimum peak prominence of joint angles [rad]',
              1e-9, 100.0),
    ParamSpec('peak_window_s', 1.0, 'window over which peak prominence is measured [s]', 0.006,
              60.0),
    ParamSpec('relative_prominence', 0.6,
              'keep a peak only if its prominence is at least this fraction of the largest '
              'within peak_window_s/2 (one peak per cycle when a stroke has two humps); 0: off',
              0.0, 0.99),
    ParamSpec('recent_peaks', 50, 'peaks used by the steady-state figures', 2, 10000),
    ParamSpec('settle_spread_rel', 0.02,
              'settled when the peak spread stays under this fraction of the mean |peak|',
              1e-6, 10.0),
    ParamSpec('settle_window', 5, 'peaks per spread window of the settling test', 2, 1000),
    ParamSpec('section_phase_rad', 0.0,
              'flap phase of the stroboscopic section (one value per cycle) [rad]', -6.3, 6.3),
    ParamSpec('lowpass_decimation', 1, 'publish every n-th low-pass sample', 1, 10000),
    ParamSpec('intake_period_s', 0.01,
              'how often the worker thread drains the subscriptions [s]', 0.0002, 0.5),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics [s]', 0.05, 60.0),
)


class _DrainedByWorker(CallbackGroup):
    """Callback group the executor never runs: its subscriptions are drained by our thread."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


def _never_called(_msg: Any) -> None:  # pragma: no cover - the executor never runs these
    raise AssertionError('drained subscriptions are not executed by the executor')


class AnalysisNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('analysis_node', **kwargs)
        p = declare_parameters(self, SPECS)
        self.params = p
        self.config = AnalysisConfig.from_mapping(p)
        nyquist = 0.5 * p['sample_rate_hz']
        if p['cutoff_hz'] >= nyquist:
            raise ParameterError('cutoff_hz', p['cutoff_hz'],
                                 f'float in (0, {nyquist!r}), below the Nyquist frequency of '
                                 f"sample_rate_hz {p['sample_rate_hz']!r}")
        try:
            self.sources = {s: SourceAnalysis(s, self.config) for s in SOURCES}
            self.signals = {sig.name: sig for src in self.sources.values()
                            for sig in src.signals.values()}
            joints = [j.strip() for j in p['joint_signals'].split(',') if j.strip()]
            for j in joints:   # the twin's joints take their flap phase from its currents
                self.signals[f'twin/{j}'] = SignalAnalysis(
                    f'twin/{j}', 'rad', self.config, track=self.sources['twin'].track)
        except AnalysisError as exc:
            raise ParameterError('peak_window_s/cutoff_hz', p['peak_window_s'], str(exc)) \
                from None
        self.joints = joints
        any_sig = self.signals['rig/upstroke']
        # how far behind its newest sample the rig's peak detector decides: half a window for
        # the prominence, another half for the dominance rule
        stages = 2 if any_sig.settings.relative_prominence > 0.0 else 1
        decision_lag = (stages * (any_sig.settings.wlen // 2) / p['sample_rate_hz']
                        + any_sig.design.group_delay_s)
        self.comparators = {m: CycleComparator(decision_lag) for m in MOTORS}
        self.last_rx = {s: math.nan for s in SOURCES}
        self.decimation_phase = {s: 0 for s in SOURCES}
        self.joint_messages = 0
        self.errors = 0
        self.last_error = ''
        self.return_maps_published = 0
        self.comparisons_published = 0
        self._drained = _DrainedByWorker()
        self._subs = {
            s: self.create_subscription(MotorCurrents, INPUT_TOPICS[s], _never_called,
                                        INTAKE_QOS, callback_group=self._drained)
            for s in SOURCES}
        self._joint_sub = None
        if joints:
            self._joint_sub = self.create_subscription(
                JointState, JOINT_STATES_TOPIC, _never_called, INTAKE_QOS,
                callback_group=self._drained)
        self._pub_lowpass = {s: self.create_publisher(MotorCurrents, LOWPASS_TOPICS[s],
                                                      SAMPLES) for s in SOURCES}
        self._pub_map = self.create_publisher(ReturnMap, RETURN_MAP_TOPIC, RESULTS_QOS)
        self._pub_cmp = self.create_publisher(CycleComparison, COMPARISON_TOPIC,
                                              RESULTS_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._timer = self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._drain_loop, name='analysis_intake',
                                        daemon=True)
        self._worker.start()
        self.get_logger().info(
            f"analysing {self._subs['rig'].topic_name} (rig) and "
            f"{self._subs['twin'].topic_name} (twin)"
            + (f", joints {joints} of {self._joint_sub.topic_name}" if joints else '')
            + f"; low-pass order {p['filter_order']} at {p['cutoff_hz']} Hz "
            f"(group delay {any_sig.design.group_delay_s * 1e3:.1f} ms), "
            f"peak prominence {p['current_prominence_a']} A over {p['peak_window_s']} s")

    # -- worker thread -------------------------------------------------------------------
    @staticmethod
    def _take_all(sub: Any, limit: int = 5000) -> list[Any]:
        out = []
        with sub.handle:
            for _ in range(limit):
                got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is None:
                    break
                out.append(got[0])
        return out

    def _drain_loop(self) -> None:
        period = self.params['intake_period_s']
        while not self._stop.is_set():
            try:
                for s, sub in self._subs.items():
                    msgs = self._take_all(sub)
                    if msgs:
                        with self._lock:
                            self._process_currents(s, msgs)
                if self._joint_sub is not None:
                    msgs = self._take_all(self._joint_sub)
                    if msgs:
                        with self._lock:
                            self._process_joints(msgs)
            except Exception as exc:  # noqa: BLE001 - keep the analysis alive, count and report
                if self._stop.is_set() or not self.context.ok():
                    break
                self.errors += 1
                self.last_error = f'{type(exc).__name__}: {exc}'
                self.get_logger().error(f'analysis step failed: {self.last_error}',
                                        throttle_duration_sec=5.0)
            self._stop.wait(period)

    def _process_currents(self, source: str, msgs: list[MotorCurrents]) -> None:
        arr = currents_arrays(msgs)
        self.last_rx[source] = time.monotonic()
        t = arr['t']
        out = self.sources[source].process(t, arr['seq'], arr['upstroke'], arr['downstroke'],
                                           arr['phase'])
        for motor, (y, new) in out.items():
            sig = self.signals[f'{source}/{motor}']
            self._publish_return_maps(sig, new)
            cmp = self.comparators[motor]
            add = cmp.add_rig if source == 'rig' else cmp.add_twin
            add(t, y, sig.comparison_times(new))
            for c in cmp.ready():
                msg = comparison_message(motor, c)
                msg.header.stamp = self.get_clock().now().to_msg()
                self._pub_cmp.publish(msg)
                self.comparisons_published += 1
        dec = self.params['lowpass_decimation']
        pub = self._pub_lowpass[source]
        cutoff, order = self.params['cutoff_hz'], self.params['filter_order']
        up, down = out['upstroke'][0], out['downstroke'][0]
        start = (-self.decimation_phase[source]) % dec
        for i in range(start, len(msgs), dec):
            pub.publish(lowpass_message(msgs[i], float(up[i]), float(down[i]), cutoff, order))
        self.decimation_phase[source] = (self.decimation_phase[source] + len(msgs)) % dec

    def _process_joints(self, msgs: list[JointState]) -> None:
        self.joint_messages += len(msgs)
        t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs])
        for j in self.joints:
            sig = self.signals[f'twin/{j}']
            _, new = sig.process(t, np.array([_position(m, j) for m in msgs]))
            self._publish_return_maps(sig, new)

    def _publish_return_maps(self, sig: SignalAnalysis, new: dict) -> None:
        for kind, times, values, fig in sig.maps_of(new):
            msg = return_map_message(sig.name, sig.unit, times, values, fig,
                                     self.config.recent_peaks, kind,
                                     self.config.section_phase_rad)
            msg.header.stamp = self.get_clock().now().to_msg()
            self._pub_map.publish(msg)
            self.return_maps_published += 1

    # -- executor side ---------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        with self._lock:
            for s, src in self.sources.items():
                st = DiagnosticStatus(name=f'analysis_node: {s}', hardware_id=s)
                stale = not (now - self.last_rx[s] < 2.0)
                nan = src.nan_skipped
                if src.messages == 0:
                    st.level, st.message = DiagnosticStatus.WARN, 'no samples yet'
                elif stale:
                    st.level, st.message = DiagnosticStatus.WARN, 'no samples for 2 s'
                elif self.errors:
                    st.level, st.message = DiagnosticStatus.ERROR, self.last_error
                elif nan:
                    st.level, st.message = DiagnosticStatus.WARN, f'{nan} NaN samples skipped'
                else:
                    st.level, st.message = DiagnosticStatus.OK, 'analysing'
                values = {'messages': src.messages, 'sequence_gaps': src.seq_gaps,
                          'nan_skipped': nan, 'flap_phase_known': src.track.known,
                          'errors': self.errors,
                          'return_maps_published': self.return_maps_published,
                          'comparisons_published': self.comparisons_published}
                for m, sig in src.signals.items():
                    values[f'{m}_peaks'] = sig.history.count
                    values[f'{m}_nan_skipped'] = sig.nan_skipped
                st.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
                arr.status.append(st)
        self._pub_diag.publish(arr)

    def close(self) -> None:
        self._stop.set()
        if self._worker.is_alive():
            self._worker.join(timeout=1.5)


def _position(msg: JointState, joint: str) -> float:
    try:
        return float(msg.position[list(msg.name).index(joint)])
    except (ValueError, IndexError):
        return math.nan


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: AnalysisNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
