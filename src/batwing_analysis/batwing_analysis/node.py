"""analysis_node: low-pass series, return maps and rig-against-twin comparison, live.

Subscriptions are drained by a worker thread (:meth:`batwing_common.drain.DrainedSubscriptions
.within` this node: every ``intake_period_s`` it takes what each subscription holds), not by the
executor: a message then costs the taking plus its share of one batched numpy pass, instead of
an executor callback each (see the throughput note). The executor only runs the diagnostics
timer, so no callback ever blocks. Outputs are published from the worker thread.

One clock: stamps from the node's ROS clock; ``time.monotonic`` only for a source's silence.
Tunable (README): cutoff, prominences, figure settings (``pipeline.retune_all``).
"""

from __future__ import annotations

from dataclasses import replace
import math
import threading
import time
from typing import Any, Hashable, Sequence

from batwing_common import limits, topics
from batwing_common.drain import DrainedSubscriptions, Taker
from batwing_common.node_main import run_node
from batwing_common.worker import worker_died
from batwing_common.params import ParameterError, ParamSpec, declare_parameters
from batwing_common.qos import SAMPLES, STATUS, with_depth
from batwing_common.stamps import stamp_s
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState

from batwing_msgs.msg import CycleComparison, MotorCurrents, ReturnMap

from batwing_analysis.conversions import (comparison_message, currents_arrays_cdr,
                                          lowpass_cdr, return_map_message)
from batwing_analysis.errors import AnalysisError, SignalError
from batwing_analysis.pipeline import (MOTORS, AnalysisConfig, SignalAnalysis, SourceAnalysis,
                                       retune_all)
from batwing_analysis.return_map import CycleComparator

SOURCES = ('rig', 'twin')
#: Topics, relative to the node's namespace (``batwing``: the launch file, batwing-run; the
#: names' home is batwing_common.topics); another input or output is a remap
#: (``-r motor_currents:=/elsewhere``), not a parameter.
INPUT_TOPICS = dict(topics.CURRENTS)
JOINT_STATES_TOPIC = topics.SIM_JOINT_STATES     # read only when joint_signals is not empty
LOWPASS_TOPICS = dict(topics.LOWPASS)            # inputs, analysis low-pass
RETURN_MAP_TOPIC = topics.ANALYSIS_RETURN_MAP    # a ReturnMap each time a signal has a new peak
COMPARISON_TOPIC = topics.ANALYSIS_COMPARISON    # a CycleComparison per twin cycle
#: SAMPLES with a deeper local history: 2 s at 1 kHz rides out a stalled worker thread
#: (history depth is local to the subscriber and does not affect QoS compatibility).
INTAKE_QOS = with_depth(SAMPLES, 2000)
#: STATUS with a deeper history, so that a burst of peaks never overwrites an undelivered map.
RESULTS_QOS = with_depth(STATUS, 100)
_D = AnalysisConfig()     # the defaults of the analysis settings (one home: pipeline.py)
SPECS = (
    ParamSpec('joint_signals', '',
              'comma-separated joint names of the twin analysed as signals "twin/<joint>" '
              '(Poincare section of the twin); empty: none'),
    ParamSpec('sample_rate_hz', _D.sample_rate_hz, 'nominal sample rate of the inputs [Hz]',
              *map(float, limits.SAMPLE_RATE_RANGE_HZ)),
    ParamSpec('cutoff_hz', _D.cutoff_hz, 'analysis low-pass -3 dB cutoff [Hz], below Nyquist',
              0.001, 50000.0, read_only=False),
    ParamSpec('filter_order', _D.filter_order, 'analysis low-pass Butterworth order', 1, 12),
    ParamSpec('current_prominence_a', _D.current_prominence_a, 'minimum peak prominence of '
              'currents [A] (why this default: pipeline.py)', 1e-9, 1000.0, read_only=False),
    ParamSpec('angle_prominence_rad', _D.angle_prominence_rad, 'minimum peak prominence of '
              'joint angles [rad]', 1e-9, 100.0, read_only=False),
    ParamSpec('peak_window_s', _D.peak_window_s,
              'window over which peak prominence is measured [s]', 0.006, 60.0),
    ParamSpec('relative_prominence', _D.relative_prominence,
              'keep a peak only if its prominence is at least this fraction of the largest '
              'within peak_window_s/2 (one peak per cycle when a stroke has two humps); 0: off '
              '(not switched on or off at run time)', 0.0, 0.99, read_only=False),
    ParamSpec('recent_peaks', _D.recent_peaks, 'peaks used by the steady-state figures', 2,
              10000, read_only=False),
    ParamSpec('settle_spread_rel', _D.settle_spread_rel, 'settled when the peak spread stays '
              'under this fraction of the mean |peak|', 1e-6, 10.0, read_only=False),
    ParamSpec('settle_window', _D.settle_window, 'peaks per spread window of the settling test',
              2, 1000, read_only=False),
    ParamSpec('section_phase_rad', _D.section_phase_rad,
              'flap phase of the stroboscopic section (one value per cycle) [rad]', -6.3, 6.3),
    ParamSpec('lowpass_decimation', 1, 'publish every n-th low-pass sample', 1, 10000),
    ParamSpec('intake_period_s', 0.01,
              'how often the worker thread drains the subscriptions [s]', 0.0002, 0.5),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics [s]', 0.05, 60.0),
)


#: a sample stamped more than this ahead of the node's clock is dropped [s] (pipeline
#: SourceAnalysis.process ``not_after``): a second publisher's garbage stamps would otherwise
#: hold back every true sample until the clock caught up with them
MAX_STAMP_LEAD_S = 1.0
#: messages taken from one subscription per intake pass (the rest waits for the next pass)
INTAKE_BATCH = 5000
JOINTS = 'joints'        # the drain's key of the joint-state subscription


class AnalysisNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__('analysis_node', **kwargs)
        p = declare_parameters(self, SPECS, self._on_change)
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
        except (AnalysisError, SignalError) as exc:
            raise ParameterError('peak_window_s/cutoff_hz', p['peak_window_s'], str(exc)) \
                from None
        self.joints = joints
        any_sig = self.signals['rig/upstroke']
        self.comparators = {m: CycleComparator(self._decision_lag(),
                                               delay_s=any_sig.design.group_delay_s)
                            for m in MOTORS}
        self.last_rx = {s: math.nan for s in SOURCES}
        self.decimation_phase = {s: 0 for s in SOURCES}
        self.joint_messages = 0
        self.errors = 0
        self.last_error = ''
        self.return_maps_published = 0
        self.comparisons_published = 0
        self._lock = threading.Lock()
        self.exit_code, self.worker_error = 0, ''    # worker_died: the intake thread died
        self._drain = DrainedSubscriptions.within(
            self, on_pass=self._intake, period_s=p['intake_period_s'],
            on_error=self._on_intake_error, on_died=self._on_intake_died)
        for s in SOURCES:
            # raw: read and re-published as CDR bytes (conversions.currents_arrays_cdr,
            # lowpass_cdr), no message objects at 2 x 1 kHz
            self._drain.add(s, MotorCurrents, INPUT_TOPICS[s], INTAKE_QOS, raw=True)
        if joints:
            self._drain.add(JOINTS, JointState, JOINT_STATES_TOPIC, INTAKE_QOS, raw=False)
        self._pub_lowpass = {s: self.create_publisher(MotorCurrents, LOWPASS_TOPICS[s],
                                                      SAMPLES) for s in SOURCES}
        self._pub_map = self.create_publisher(ReturnMap, RETURN_MAP_TOPIC, RESULTS_QOS)
        self._pub_cmp = self.create_publisher(CycleComparison, COMPARISON_TOPIC,
                                              RESULTS_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self._timer = self.create_timer(p['diagnostics_period_s'], self._publish_diagnostics)
        self._drain.start()
        self.get_logger().info(
            f"analysing {self.resolve_topic_name(INPUT_TOPICS['rig'])} (rig) and "
            f"{self.resolve_topic_name(INPUT_TOPICS['twin'])} (twin)"
            + (f", joints {joints} of {self.resolve_topic_name(JOINT_STATES_TOPIC)}"
               if joints else '')
            + f"; low-pass order {p['filter_order']} at {p['cutoff_hz']} Hz "
            f"(group delay {any_sig.design.group_delay_s * 1e3:.1f} ms), "
            f"peak prominence {p['current_prominence_a']} A over {p['peak_window_s']} s")

    def _decision_lag(self) -> float:
        # how far behind its newest sample the rig's peak detector decides: half a window for
        # the prominence, another half for the dominance rule
        sig = self.signals['rig/upstroke']
        stages = 2 if sig.settings.relative_prominence > 0.0 else 1
        return (stages * (sig.settings.wlen // 2) / self.params['sample_rate_hz']
                + sig.design.group_delay_s)

    def _on_change(self, changes: dict[str, Any]) -> None:
        """Tunable parameters at run time (batwing_common.params): every signal retuned, or
        none (AnalysisError, a ValueError: refused with its message)."""
        config = replace(self.config, **changes)
        with self._lock:
            retune_all(self.signals.values(), config)
            self.config = config
            for cmp in self.comparators.values():
                cmp.rig_decision_lag_s = self._decision_lag()
                cmp.delay_s = self.signals['rig/upstroke'].design.group_delay_s
        self.get_logger().info(f'retuned: {changes}')

    # -- worker thread -------------------------------------------------------------------
    def _intake(self, queues: Sequence[tuple[Taker, Hashable]]) -> int:
        """One pass: each subscription's messages (up to INTAKE_BATCH) through the pipeline."""
        got = 0
        for take, key in queues:
            msgs = [m for m, _info in take.batch(INTAKE_BATCH)]
            if msgs:
                got += len(msgs)
                with self._lock:
                    if key == JOINTS:
                        self._process_joints(msgs)
                    else:
                        self._process_currents(key, msgs)
        return got

    def _on_intake_error(self, exc: BaseException) -> bool:
        """Keep the analysis alive: count and report a failed step (not at shutdown)."""
        if not self.context.ok():
            return False
        self.errors += 1
        self.last_error = f'{type(exc).__name__}: {exc}'
        self.get_logger().error(f'analysis step failed: {self.last_error}',
                                throttle_duration_sec=5.0)
        return True

    def _on_intake_died(self, why: str) -> None:
        """The intake thread ended (a failure its error handler could not contain): ERROR on
        /diagnostics with the cause and exit 3, never an analysis that went quiet."""
        worker_died(self, why, self._publish_diagnostics)

    def _process_currents(self, source: str, msgs: list[bytes]) -> None:
        arr = currents_arrays_cdr(msgs)
        self.last_rx[source] = time.monotonic()
        t = arr['t']
        src = self.sources[source]
        now = self.get_clock().now().nanoseconds * 1e-9
        # a stamp more than MAX_STAMP_LEAD_S ahead of this node's clock is not a sample yet
        # (another publisher's garbage); no check while the clock is unset (sim time at 0)
        not_after = now + MAX_STAMP_LEAD_S if now > 0.0 else math.inf
        out = src.process(t, arr['seq'], arr['upstroke'], arr['downstroke'], arr['phase'],
                          not_after=not_after)
        keep = src.last_keep
        if not keep.all():       # dropped stamps: the comparison and outputs skip them
            idx = np.flatnonzero(keep)
            msgs = [msgs[i] for i in idx]
            t = t[keep]
            arr = {k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape
                       else v) for k, v in arr.items()}
            out = {m: (y[keep], new) for m, (y, new) in out.items()}
        for motor, (y, new) in out.items():
            sig = self.signals[f'{source}/{motor}']
            self._publish_return_maps(sig, new)
            cmp = self.comparators[motor]
            add = cmp.add_rig if source == 'rig' else cmp.add_twin
            add(t, y, sig.comparison_times(new), arr['phase'])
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
            pub.publish(lowpass_cdr(msgs[i], float(up[i]), float(down[i]), cutoff, order))
        self.decimation_phase[source] = (self.decimation_phase[source] + len(msgs)) % dec

    def _process_joints(self, msgs: list[JointState]) -> None:
        self.joint_messages += len(msgs)
        t = np.array([stamp_s(m.header.stamp) for m in msgs])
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
                bad = src.out_of_range + src.stamps_dropped
                if self.worker_error:
                    st.level, st.message = DiagnosticStatus.ERROR, self.worker_error
                elif src.messages == 0:
                    st.level, st.message = DiagnosticStatus.WARN, 'no samples yet'
                elif stale:
                    st.level, st.message = DiagnosticStatus.WARN, 'no samples for 2 s'
                elif self.errors:
                    st.level, st.message = DiagnosticStatus.ERROR, self.last_error
                elif bad:
                    st.level, st.message = DiagnosticStatus.WARN, (
                        f'{src.out_of_range} samples beyond the physical range and '
                        f'{src.stamps_dropped} out of stamp order skipped')
                elif nan:
                    st.level, st.message = DiagnosticStatus.WARN, f'{nan} NaN samples skipped'
                else:
                    st.level, st.message = DiagnosticStatus.OK, 'analysing'
                values = {'messages': src.messages, 'sequence_gaps': src.seq_gaps,
                          'nan_skipped': nan, 'out_of_range': src.out_of_range,
                          'stamps_dropped': src.stamps_dropped,
                          'flap_phase_known': src.track.known,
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
        self._drain.stop()


def _position(msg: JointState, joint: str) -> float:
    try:
        return float(msg.position[list(msg.name).index(joint)])
    except (ValueError, IndexError):
        return math.nan


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: AnalysisNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
