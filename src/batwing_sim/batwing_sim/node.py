"""sim_node: the digital twin on ROS, following /batwing/flap_command like the rig does.

A publishing thread paced by the node's clock (ROS time: with ``use_sim_time`` it waits for the
clock's jump callback, which fires at every /clock update, or for ``close()``; otherwise it
sleeps plainly on the same system time; either way never unboundedly) wakes at every
sample time t_k = t_0 + k / ``publish_rate_hz`` (``compute_lead_s`` before it on system time,
at most one period: by default the next sample is computed as soon as the last one is out, so
the thread wakes once per sample, at its time),
advances the twin to exactly t_k (RK4 at its own ``dt_s``) and, at t_k, publishes the sample,
stamped t_k, on sim/{joint_states, aero_wrench, tip,
motor_currents, wing_state} (relative: /batwing/sim/... under ``-r __ns:=/batwing``, which the
launch file and batwing-run set). A late wake-up publishes the due samples at once
(no gaps; more than ``max_lag_s`` behind, it skips ahead and counts it; falling behind raises
/diagnostics WARN, then ERROR: :class:`batwing_sim.monitor.LagMonitor`). A sample that has left
the model (:func:`batwing_sim.monitor.divergence`) is not published: ERROR, the twin restarts
from rest, counted. ``dt_s`` above the step that stays stable up to ``max_frequency_hz``
(:func:`batwing_sim.twin.max_stable_dt_s`) is refused at start-up. The executor runs the
flap-command subscription and the /diagnostics timer; a lock guards the twin. Flap commands act
at their arrival time; the schedule's phase then follows the rig's reported crank phase where
there is one (``follow_rig_phase``; batwing_sim.phase_follow says why).
One clock: the ROS clock paces and stamps; steady time only for durations in /diagnostics.
Tunable: ``joint_damping_n_m_s`` (``Twin.set_joint_damping``); the rest is read-only.
All physics is in the ROS-free :mod:`batwing_sim.twin`. (A thread rather
than an executor timer: the sample grid stays exact and the executor's per-callback overhead
stays off the 500-1000 Hz path.)
"""

from __future__ import annotations

import os
import sys
from collections import deque
import threading
import time
from typing import Any

from batwing_common.drain import DrainedSubscriptions
from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, declare_parameters
from batwing_common.qos import COMMANDS, LATEST, SAMPLES
from batwing_common.realtime import enter_realtime
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from batwing_msgs.msg import FlapCommand, MotorCurrents, WingState

from batwing_sim import conversions, fast, monitor
from batwing_sim.params import ParamsError, load_params
from batwing_sim.phase_follow import PhaseFollower
from batwing_sim.schedule import ScheduleError
from batwing_sim.node_params import SPECS
from batwing_sim.twin import max_stable_dt_s, Twin, TwinDivergedError, TwinError

RIG_PHASE_PERIOD_S = 0.05     # the phase follower: the latest rig sample at 20 Hz (tau 0.5 s)


class SimNode(Node):
    """Wires parameters, a timer, one subscription and five publishers to a Twin."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('sim_node', **kwargs)
        p = declare_parameters(self, SPECS, self._on_change)
        self.cfg = p
        try:
            params = self._file_params = load_params(p['params_file'] or None)
            if p['joint_damping_n_m_s'] >= 0.0:
                params = params.with_(c_v_n_m_s=p['joint_damping_n_m_s'])
        except ParamsError as exc:
            raise ParameterError('params_file', p['params_file'], str(exc)) from None
        self.params = params
        dt_hi = max_stable_dt_s(p['max_frequency_hz'])
        if p['dt_s'] > dt_hi:
            raise ParameterError('dt_s', p['dt_s'], f"float in [1e-06, {dt_hi!r}]: "
                                 f"the RK4 steps stable for flaps up to max_frequency_hz "
                                 f"{p['max_frequency_hz']!r} Hz (MODEL.md, Step size)")
        fast.warm_up()
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = Twin(params, dt_s=p['dt_s'], t0_s=0.0,
                         max_frequency_hz=p['max_frequency_hz'])
        self._frame = p['frame_id']
        self.pub_joints = self.create_publisher(JointState, 'sim/joint_states', SAMPLES)
        self.pub_wrench = self.create_publisher(WrenchStamped, 'sim/aero_wrench', SAMPLES)
        self.pub_tip = self.create_publisher(PointStamped, 'sim/tip', SAMPLES)
        self.pub_currents = self.create_publisher(MotorCurrents, 'sim/motor_currents', SAMPLES)
        self.pub_state = (self.create_publisher(WingState, 'sim/wing_state', SAMPLES)
                          if p['publish_wing_state'] else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(FlapCommand, 'flap_command', self._on_command, COMMANDS)
        self.follower = PhaseFollower(p['phase_follow_tau_s'], p['rig_phase_offset_rad'])
        self._rig = None      # the rig's samples, drained by a thread (not the executor)
        self._rig_seen = 0
        if p['follow_rig_phase']:
            # the latest rig sample every RIG_PHASE_PERIOD_S (qos.LATEST: no acknowledgements,
            # nothing queued): the follower is rate-free, and the driver's writer and this
            # process's DDS threads then do nothing per sample for this reader but the send
            self._rig = DrainedSubscriptions(self.context, '_sim_rig_phase', self._on_rig,
                                             period_s=RIG_PHASE_PERIOD_S)
            self._rig.add('rig', MotorCurrents, self.resolve_topic_name('motor_currents'),
                          LATEST)     # resolved here: this node's namespace and remaps
            self._rig.start()
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics)
        self.published = self.commands = self.rejected = self.resets = 0
        self.skipped = self.divergences = 0
        self.last_error = ''
        self.max_tick_s = 0.0
        self._diverged: deque[str] = deque()   # until a /diagnostics message reports them
        self.lag = monitor.LagMonitor(self._origin_ns * 1e-9, 1.0 / p['publish_rate_hz'],
                                      p['lag_warn_s'], p['lag_error_after_s'])
        self.last_sample = None
        self._lock = threading.Lock()
        # per sample only the changing fields patched into CDR bytes (conversions.SampleCdr);
        # BATWING_SIM_PUBLISH=messages: reused rclpy messages instead (bench/graph_timing.py)
        fill = {'messages': conversions.SampleMessages}.get(
            os.environ.get('BATWING_SIM_PUBLISH', ''), conversions.SampleCdr)
        self._msgs = fill(params.ratio_3, params.ratio_4, self._frame)
        self._period_ns = int(round(1e9 / p['publish_rate_hz']))
        self._k = 1
        self._wall_periods: list[float] = []
        self._delays: list[float] = []   # sample time -> its last publish returned [s]
        self._last_wall = None
        self._running = True
        self._wake = threading.Event()   # a /clock update, a clock change, or close()
        self._jump = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=Duration(nanoseconds=1),
                          min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            post_callback=lambda _jump: self._wake.set())
        self._thread = threading.Thread(target=self._loop, name='sim_publisher', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"twin up: {p['publish_rate_hz']} Hz, dt {p['dt_s']} s, damping "
            f'{params.c_v_n_m_s} N m s/rad, params {p["params_file"] or "Table I"}')

    def _on_change(self, changes: dict[str, Any]) -> None:
        """joint_damping_n_m_s at run time (negative: the parameter file's), applied to the
        running twin; ParamsError (a ValueError) refuses it."""
        c_v = changes['joint_damping_n_m_s']
        c_v = self._file_params.c_v_n_m_s if c_v < 0.0 else c_v
        with self._lock:
            self.twin.set_joint_damping(c_v)
            self.params = self.twin.params
        self.get_logger().info(f'joint damping now {c_v} N m s/rad')

    def _now_s(self) -> float:
        return (self.get_clock().now().nanoseconds - self._origin_ns) * 1e-9

    def _reset(self, why: str, diverged: bool = False) -> None:
        """The clock jumped (bag loop, sim restart) or the twin diverged: restart from rest."""
        self.resets += not diverged
        self.divergences += diverged
        self.last_error = why
        log = self.get_logger().error if diverged else self.get_logger().warning
        log(why + ': twin restarted from rest')
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = Twin(self.params, dt_s=self.cfg['dt_s'], t0_s=0.0,
                         max_frequency_hz=self.cfg['max_frequency_hz'])
        self.follower.reset()

    def _on_command(self, msg: FlapCommand) -> None:
        enable, f, ramp = conversions.flap_command(msg)
        try:
            with self._lock:
                # at its arrival, but never past the next sample time (that is not yet out)
                next_sample = self._k * self._period_ns * 1e-9
                t = min(max(self._now_s(), self.twin.time_s), next_sample)
                self.twin.command(enable, f, ramp, max(t, self.twin.time_s))
            self.commands += 1
        except (ScheduleError, TwinError) as exc:
            self.rejected += 1
            self.last_error = f'flap command refused: {exc}'
            self.get_logger().warning(self.last_error, throttle_duration_sec=1.0)

    def _on_rig(self, _key: Any, data: bytes, _info: dict) -> None:
        self._rig_seen += 1
        msg = deserialize_message(data, MotorCurrents)
        t = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
             - self._origin_ns) * 1e-9
        with self._lock:
            self.twin.follow_phase(self.follower, t, msg.flap_phase_rad)

    def _loop(self) -> None:
        rt = enter_realtime(self.cfg['realtime_priority'], 'sim_node publisher thread',
                            'sim_publisher')
        if rt.message:
            (self.get_logger().warning if rt.refused else self.get_logger().info)(rt.message)
        clock = self.get_clock()
        lead_ns = int(round(self.cfg['compute_lead_s'] * 1e9))
        try:
            while self._running and self.context.ok():
                self._wake.clear()
                target = self._origin_ns + self._k * self._period_ns
                now = clock.now().nanoseconds
                sim_time = getattr(clock, 'ros_time_is_active', False)
                if now < target - (0 if sim_time else lead_ns):
                    if sim_time:
                        self._wake.wait(0.1)   # sim time may stand still (no /clock)
                    else:          # system time: a plain sleep is cheaper than a clock event
                        time.sleep(min((target - lead_ns - now) * 1e-9, 0.05))
                    continue       # re-read the clock
                self._tick(now, target)
        except Exception as exc:  # noqa: BLE001 - shutdown races end the loop, anything else logged
            if self._running and self.context.ok():
                self.last_error = f'publisher thread stopped: {exc!r}'
                print(f'[sim_node] {self.last_error}', file=sys.stderr, flush=True)

    def _tick(self, now_ns: int, target_ns: int) -> None:
        start = time.perf_counter()
        with self._lock:
            t = (target_ns - self._origin_ns) * 1e-9
            if now_ns - target_ns > self.cfg['max_clock_jump_s'] * 1e9:
                self._reset(f'clock jumped ahead by {(now_ns - target_ns) * 1e-9:.3f} s')
                self._k = 1
                return
            if t < self.twin.time_s - 1e-9 or now_ns < self._origin_ns:
                self._reset(f'clock jumped back by {self.twin.time_s - t:.3f} s')
                self._k = 1
                return
            skipped = 0
            if now_ns - target_ns > self.cfg['max_lag_s'] * 1e9:
                skipped = int((now_ns - self._origin_ns) // self._period_ns - self._k)
                self.skipped += skipped
                self.last_error = (f'{skipped} samples skipped: '
                                   f'{(now_ns - target_ns) * 1e-9:.3f} s behind')
                self.get_logger().warning(self.last_error, throttle_duration_sec=5.0)
                self._k += skipped
                target_ns = self._origin_ns + self._k * self._period_ns
                t = (target_ns - self._origin_ns) * 1e-9
            self.lag.begin(target_ns * 1e-9, now_ns * 1e-9, skipped)
            try:
                sample = self.twin.advance_to(t)
                why = monitor.divergence(self.params, sample.q, sample.qd)
            except TwinDivergedError as exc:
                why = str(exc)
            if why is not None:
                self._diverged.append(f'diverged at t {t:.3f} s: {why}')
                self._reset(self._diverged[-1], diverged=True)
                self._k = 1
                return
        joints, wrench, tip, currents, state = self._msgs.fill(sample, target_ns)
        held_s = 0.0
        if now_ns < target_ns:        # computed ahead (compute_lead_s): out at its time
            held_s = max(0.0, (target_ns - self.get_clock().now().nanoseconds) * 1e-9)
            if held_s:
                time.sleep(held_s)
        self.pub_joints.publish(joints)
        self.pub_wrench.publish(wrench)
        self.pub_tip.publish(tip)
        self.pub_currents.publish(currents)
        if self.pub_state is not None:
            self.pub_state.publish(state)
        self._k += 1
        self.published += 1
        self.last_sample = sample
        wall = time.monotonic()
        if self._last_wall is not None and len(self._wall_periods) < 100000:
            self._wall_periods.append(wall - self._last_wall)
        self._last_wall = wall
        elapsed_s = time.perf_counter() - start
        if len(self._delays) < 100000:        # published this long after the sample's time
            self._delays.append((now_ns - target_ns) * 1e-9 + elapsed_s)
        self.max_tick_s = max(self.max_tick_s, elapsed_s - held_s)

    def _on_diagnostics(self) -> None:
        s = self.last_sample
        st = DiagnosticStatus()
        st.name = 'sim_node: twin'
        st.hardware_id = 'batwing_twin'
        level, st.message = monitor.twin_health(s)
        lag_level, lag_msg = self.lag.evaluate(self.get_clock().now().nanoseconds * 1e-9)
        if lag_level > level:
            level, st.message = lag_level, lag_msg
        while self._diverged:     # the publisher appends, this pops: no lock needed
            level = monitor.ERROR
            st.message = self._diverged.popleft() + ': twin restarted from rest'

        st.level = bytes([level])
        values = {
            'sim_time_s': f'{self.twin.time_s:.6f}', 'samples_published': str(self.published),
            'commands_accepted': str(self.commands), 'commands_rejected': str(self.rejected),
            'clock_resets': str(self.resets), 'dt_s': repr(self.cfg['dt_s']),
            'joint_damping_n_m_s': repr(self.params.c_v_n_m_s),
            'publish_rate_hz': repr(self.cfg['publish_rate_hz']),
            'max_tick_ms': f'{1e3 * self.max_tick_s:.3f}', 'last_error': self.last_error,
            'rig_phase_offset_rad': f'{self.twin.schedule.offset_rad:.4f}',
            'rig_phase_error_rad': f'{self.follower.last_error_rad:.4f}',
            'rig_phase_held': str(self.follower.held),
        }
        periods, self._wall_periods = self._wall_periods, []
        delays, self._delays = self._delays, []
        values.update(monitor.timing_values(periods, delays, self._period_ns * 1e-9))
        values['samples_skipped'] = str(self.skipped)
        values['divergences'] = str(self.divergences)
        values.update(monitor.sample_values(s))
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.pub_diag.publish(arr)
        self.max_tick_s = 0.0

    def close(self) -> None:
        """Stop and join the publisher thread; print the totals (the context may be gone)."""
        self._running = False
        if self._rig is not None:
            self._rig.close()
        self._wake.set()
        self._thread.join(timeout=1.0)
        self._jump.unregister()
        print(f'[sim_node] twin stopped after {self.published} samples (pid {os.getpid()})',
              file=sys.stderr, flush=True)


def main(args: Any = None) -> int:
    return run_node(lambda: SimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
