"""sim_node: the digital twin on ROS, driven by the rig's measured crank or by flap commands.

**Measured drive** (``drive`` measured, the default): a drain thread takes every rig sample of
``motor_currents`` (reliable, as recorded) and hands it to :class:`batwing_sim.crank.
MeasuredTwin`, which advances the wing to that sample's stamp with the shoulder path of the
rig's measured crank angle (its rate and acceleration estimated causally); the twin's sample is
published at once on sim/{joint_states, aero_wrench, tip, motor_currents, wing_state}
(relative: /batwing/sim/... under ``-r __ns:=/batwing``) with the *rig sample's stamp*, and
sim/motor_currents carries the rig's seq: one twin sample per rig sample with a crank angle.
Gaps, NaN phases, clock and board resets: batwing_sim.crank says how each is handled; all are
counted in /diagnostics. No crank angle for ``phase_timeout_s`` (no rig, a board without an
encoder): the command schedule below takes over (one WARN), from the measured wing's state,
until a crank angle arrives again. The measured twin's output depends on the rig samples only,
never on a clock, so ``batwing-twin-replay`` recomputes it from a bag; what the bag cannot say
(rig samples this twin never received, the cycle it took a late orbit search at) is on
/diagnostics status ``sim_node: live record`` (:mod:`batwing_sim.live_record`), for the replay.
The timeouts discount stalls of the process (:mod:`batwing_sim.drive_switch`). With
``orbit_follow`` (default on) the twin moves to the settled orbit whose currents match the
rig's where the model has two (:mod:`batwing_sim.orbit_follow`: the search in a background
thread; /diagnostics ``orbit_*``); on the command schedule the same diagnostics say which orbit
the twin is on (:class:`~batwing_sim.orbit_follow.CommandWatch`: watched, never moved).

**Command drive** (``drive`` command, and the fallback): a publishing thread paced by the
node's clock (ROS time: with ``use_sim_time`` it waits for the clock's jump callback, which
fires at every /clock update, or for ``close()``; otherwise it sleeps plainly on the same
system time; either way never unboundedly) wakes at every sample time
t_k = t_0 + k / ``publish_rate_hz`` (``compute_lead_s`` before it on system time, at most one
period), advances the flap-schedule twin (:mod:`batwing_sim.twin`) to exactly t_k (RK4 at its
own ``dt_s``) and publishes the sample stamped t_k. A late wake-up publishes the due samples
at once (no gaps; more than ``max_lag_s`` behind, it skips ahead and counts it; falling behind
raises /diagnostics WARN, then ERROR: :class:`batwing_sim.monitor.LagMonitor`). Flap commands
act at their arrival time, checked by the driver's rules (batwing_common.flap_rules), and the
rig's stop latch stops the schedule (RigStatus.stop_latched).

Either way a sample that has left the model (:func:`batwing_sim.monitor.divergence`: not
finite, or q2 outside the valid fold range) is not published: ERROR, the twin restarts from
rest, counted. ``dt_s`` above the step that stays stable up to ``max_frequency_hz``
(:func:`batwing_sim.twin.max_stable_dt_s`) is refused at start-up; it is also the longest
sub-step of the measured drive. One clock: the ROS clock paces and stamps the command drive;
the measured drive takes the rig's stamps; steady time only for durations in /diagnostics.
Tunable: ``joint_damping_n_m_s``; the rest is read-only. All physics is in the ROS-free
:mod:`batwing_sim.twin` and :mod:`batwing_sim.crank`.
"""

from __future__ import annotations

import math
import os
import sys

import numpy as np
from collections import deque
import threading
import time
from typing import Any

from batwing_common import currents_cdr, topics
from batwing_common.drain import DrainedSubscriptions
from batwing_common.node_main import EXIT_WORKER_DIED, run_node
from batwing_common.params import ParameterError, declare_parameters
from batwing_common.flap_rules import FlapLimits
from batwing_common.qos import COMMANDS, SAMPLES, STATUS
from batwing_common.realtime import enter_realtime
from batwing_common.stamps import nanoseconds
from batwing_common.waitset import SubscriptionWait
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.clock import JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState

from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus, WingState

from batwing_sim import conversions, fast, monitor
from batwing_sim.crank import EndStops, measured_twin, RigSample
from batwing_sim.command_gate import CommandGate
from batwing_sim.drive_switch import DriveSwitch
from batwing_sim.live_record import KEY as RECORD_KEY, RecordNews, STATUS_NAME as RECORD_STATUS
from batwing_sim.orbit_follow import CommandWatch
from batwing_sim.params import ParamsError, load_params
from batwing_sim.schedule import ScheduleError
from batwing_sim.timing_trace import SampleTrace
from batwing_sim.node_params import SPECS
from batwing_sim.twin import (max_stable_damping_n_m_s, max_stable_dt_s, Twin,
                               TwinDivergedError, TwinError)

TWO_PI = 2.0 * math.pi
#: a resumed command that diverges again within this long is dropped [s]
RESUME_HOLDOFF_S = 2.0
#: measured drive: the longest the rig-drive thread blocks for a rig sample (then it looks
#: at its stop flag), and the longest the idle schedule thread sleeps between checks that the
#: rig's crank still comes [s]
RIG_WAIT_S = 0.05
MEASURED_CHECK_S = 0.05
#: the publisher thread checks the drive at least every MEASURED_CHECK_S (0.1 s with sim time
#: standing still): a longer interval is a stall of the process, taken off the rig timeouts
#: (batwing_sim.drive_switch, Stalls)
STALL_S = 0.25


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
        self._check_damping(params, p['dt_s'], 'joint_damping_n_m_s'
                            if p['joint_damping_n_m_s'] >= 0.0 else 'params_file')
        dt_hi = max_stable_dt_s(p['max_frequency_hz'])
        if p['dt_s'] > dt_hi:
            raise ParameterError('dt_s', p['dt_s'], f"float in [1e-06, {dt_hi!r}]: "
                                 f"the RK4 steps stable for flaps up to max_frequency_hz "
                                 f"{p['max_frequency_hz']!r} Hz (MODEL.md, Step size)")
        fast.warm_up()
        self._stops = EndStops() if p['end_stops'] else None
        self._dead = ''           # why a work thread ended (then ERROR, exit non-zero)
        self.exit_code = 0
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = self._new_twin()
        self._frame = p['frame_id']
        self.pub_joints = self.create_publisher(JointState, topics.SIM_JOINT_STATES, SAMPLES)
        self.pub_wrench = self.create_publisher(WrenchStamped, topics.SIM_AERO_WRENCH, SAMPLES)
        self.pub_tip = self.create_publisher(PointStamped, topics.SIM_TIP, SAMPLES)
        self.pub_currents = self.create_publisher(MotorCurrents, topics.SIM_MOTOR_CURRENTS,
                                                   SAMPLES)
        self.pub_state = (self.create_publisher(WingState, topics.SIM_WING_STATE, SAMPLES)
                          if p['publish_wing_state'] else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(FlapCommand, topics.FLAP_COMMAND, self._on_command, COMMANDS)
        self._init_command_gate(p)
        # measured drive: the rig's crank (batwing_sim.crank); the command schedule publishes
        # only while no rig crank angle arrives (phase_timeout_s), or always with drive command
        self.measured = measured_twin(params, p)     # batwing-twin-replay builds the same
        if self.measured.follower is not None:   # live: a late orbit search never delays a
            self.measured.follower.block = False  # sample (counted: orbit_search_late)
        # which settled orbit the command schedule's twin is on (/diagnostics orbit_twin)
        self.orbit_watch = CommandWatch(params, p['dt_s'], self._stops)
        # the drive now (batwing_sim.drive_switch): the rig's crank, waiting for it, or the
        # command schedule; each hand-over said once (one WARN)
        self.drive = DriveSwitch(p['drive'] == 'measured', p['phase_timeout_s'],
                                 p['rig_wait_s'], time.monotonic(), stall_s=STALL_S)
        self._last_pub_stamp_ns = -1
        self._last_command: tuple[bool, float, float] | None = None
        self._resumed_at = -math.inf
        self.measured_dropped = 0
        self._rig_delays: list[float] = []   # rig sample received -> twin sample out [s]
        # every measured sample's timing, if asked for (batwing_sim.timing_trace; issue #21)
        self._trace = SampleTrace() if p['timing_trace_path'] and p['drive'] == 'measured' \
            else None
        self._rig_rt = False
        self._rig = None      # the rig's samples, drained by a thread (not the executor)
        if p['drive'] == 'measured':
            # one pass per wake-up of an rcl wait set (batwing_common.waitset), not a poll
            # every 0.2 ms: the thread wakes once per rig sample, at once (issue #23)
            self._rig = DrainedSubscriptions(self.context, '_sim_rig_drive',
                                             on_pass=self._rig_pass, idle_sleep_s=0.0,
                                             on_error=self._on_rig_error)
            self._rig_topic = self._rig.add(
                'rig', MotorCurrents, self.resolve_topic_name('motor_currents'),
                SAMPLES)     # resolved here: this node's namespace and remaps
            self.drive.topic = self._rig_topic
            # the rig's stop latch in the same pass, as messages (10 Hz): an executor wake-up
            # for each took the GIL from this thread for its Python (rclpy's wait set, the
            # message, the callback), and the twin samples that met one were late: they made
            # most of the 1 % tail of twin_after_rig (issue #21)
            self._rig.add('status', RigStatus, self.resolve_topic_name(topics.RIG_STATUS),
                          STATUS, raw=False)
            self._rig_wait = SubscriptionWait(self.context, self._rig.node.subscriptions)
        else:        # command drive: no drain thread, the executor takes the latch
            self.create_subscription(RigStatus, topics.RIG_STATUS, self._on_rig_status, STATUS)
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics)
        # the live record (batwing_sim.live_record) on /diagnostics as soon as it changes: the
        # rig-drive thread triggers a guard condition, the executor publishes (no polling)
        self._record = RecordNews()
        self._record_news = self.create_guard_condition(self._on_record_news)
        self.published = self.commands = self.rejected = self.resets = 0
        self.skipped = self.divergences = 0
        self.last_error = ''
        self.max_tick_s = 0.0
        self._diverged: deque[str] = deque()   # until a /diagnostics message reports them
        self.lag = monitor.LagMonitor(self._origin_ns * 1e-9, 1.0 / p['publish_rate_hz'],
                                      p['lag_warn_s'], p['lag_error_after_s'])
        self.last_sample = None
        self._lock = threading.Lock()
        # per sample only the changing fields written into CDR bytes, published as bytes
        self._cdr = conversions.SampleCdr(params.ratio_3, params.ratio_4, self._frame)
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
        if self._rig is not None:
            self._rig.start()
        self.get_logger().info(
            f"twin up: {p['publish_rate_hz']} Hz, dt {p['dt_s']} s, damping "
            f'{params.c_v_n_m_s} N m s/rad, params {p["params_file"] or "Table I"}')

    def _new_twin(self, **start: Any) -> Twin:
        """A command-schedule twin at time 0 with this node's parameters (``start``: u0, ud0
        for a start other than rest)."""
        return Twin(self.params, dt_s=self.cfg['dt_s'], t0_s=0.0,
                    max_frequency_hz=self.cfg['max_frequency_hz'], stops=self._stops, **start)

    @staticmethod
    def _check_damping(params: Any, dt_s: float, name: str) -> None:
        """Refuse a joint damping the twin cannot integrate at dt_s (ParameterError)."""
        top = max_stable_damping_n_m_s(params, dt_s)
        if params.c_v_n_m_s > top:
            raise ParameterError(name, params.c_v_n_m_s, f'a joint damping <= {top:.4g} N m '
                                 f's/rad: the most that RK4 at dt_s {dt_s:g} s integrates '
                                 f'stably (MODEL.md, Step size and damping)')

    def _on_change(self, changes: dict[str, Any]) -> None:
        """joint_damping_n_m_s at run time (negative: the parameter file's), applied to the
        running twin; ParamsError (a ValueError) refuses it, as does a damping the twin cannot
        integrate at its dt_s."""
        c_v = changes['joint_damping_n_m_s']
        c_v = self._file_params.c_v_n_m_s if c_v < 0.0 else c_v
        top = max_stable_damping_n_m_s(self.params, self.cfg['dt_s'])
        if c_v > top:
            raise ValueError(f'joint_damping_n_m_s {c_v!r} above {top:.4g} N m s/rad: the most '
                             f"that RK4 at dt_s {self.cfg['dt_s']:g} s integrates stably "
                             f'(MODEL.md); a smaller dt_s (a restart) allows more')
        with self._lock:
            self.twin.set_joint_damping(c_v)
            self.params = self.twin.params
            self.measured.set_params(self.params)
            self.orbit_watch.set_params(self.params)
        self.get_logger().info(f'joint damping now {c_v} N m s/rad')

    def _now_s(self) -> float:
        return (self.get_clock().now().nanoseconds - self._origin_ns) * 1e-9

    def _reset(self, why: str, diverged: bool = False) -> None:
        """The clock jumped (bag loop, sim restart) or the twin diverged: restart from rest
        and resume the last flap command, unless that command diverged again within
        RESUME_HOLDOFF_S of being resumed (then the twin stays at rest until a new one)."""
        self.resets += not diverged
        self.divergences += diverged
        now = time.monotonic()
        resume = self._last_command is not None
        if diverged:
            if now - self._resumed_at < RESUME_HOLDOFF_S:
                resume = False
                self._last_command = None
        what = ('; the last flap command resumed' if resume else
                '; the last flap command diverged again and is not resumed: send a new one'
                if diverged and self._resumed_at > -math.inf and self._last_command is None
                else '')
        self.last_error = why
        if diverged:      # one call site per severity (rclpy refuses a second one)
            self.get_logger().error(why + ': twin restarted from rest' + what)
        else:
            self.get_logger().warning(why + ': twin restarted from rest' + what)
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = self._new_twin()
        if resume:
            self._resumed_at = now
            self._resume_command(0.0)

    # ------------------------------------------- flap commands: the driver's rules, its latch
    def _init_command_gate(self, p: dict) -> None:
        """The driver's command rules with this node's limits, and the rig's stop latch from
        rig_status (RigStatus.stop_latched; transient local: a latch set before this node
        started is seen at once; taken by the rig-drive thread in measured drive, by the
        executor in command drive). batwing_sim.command_gate says what each does."""
        self.gate = CommandGate(FlapLimits(p['max_frequency_hz'], p['max_ramp_rate_hz_per_s']))

    def _command_time_s(self) -> float:
        """When a command acts (lock held): at its arrival, but never past the next sample
        time (that is not yet out), nor before the twin's time or the last command."""
        next_sample = self._k * self._period_ns * 1e-9
        t = min(max(self._now_s(), self.twin.time_s), next_sample)
        return max(t, self.twin.time_s, self.twin.schedule.segment.t0)

    def _on_command(self, msg: FlapCommand) -> None:
        enable, f, ramp = conversions.flap_command(msg)
        try:
            with self._lock:
                t = self._command_time_s()
                d = self.gate.decide(enable, f, ramp, self.twin.schedule.frequency(t))
                if d.refused is None:
                    self.twin.command(d.enable, d.frequency_hz, d.ramp_s, t)
                    self._last_command = (d.enable, d.frequency_hz, d.ramp_s)
            refused = d.refused
        except (ScheduleError, TwinError) as exc:
            refused = str(exc)
        if refused is not None:
            self.rejected += 1
            self.last_error = f'flap command refused: {refused}'
            self.get_logger().warning(self.last_error, throttle_duration_sec=1.0)
            return
        self.commands += 1
        if d.note:
            self.last_error = d.note
            self.get_logger().warning(d.note, throttle_duration_sec=1.0)

    def _on_status_taken(self, _key: Any, msg: RigStatus, _info: dict) -> None:
        self._on_rig_status(msg)

    def _on_rig_status(self, msg: RigStatus) -> None:
        """The rig's stop latch: set, the twin stops at once (enable false, ramp 0); cleared,
        it stays stopped until the next enabling command."""
        with self._lock:
            line = self.gate.rig_latch(bool(msg.stop_latched), msg.last_error)
            if line is None:
                return
            if self.gate.latched:
                self.twin.command(False, 0.0, 0.0, self._command_time_s())
        if self.gate.latched:
            self.last_error = line
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)

    def _resume_command(self, t: float) -> None:
        """The last flap command again on a fresh command twin (after a reset or a fallback),
        so that a restart does not leave the twin idle until the next command."""
        if self._last_command is not None:
            enable, f, ramp = self._last_command
            try:
                self.twin.command(enable, f, ramp, max(t, self.twin.time_s))
            except (ScheduleError, TwinError):
                pass      # it was accepted once; with other limits now: stay idle

    def _rig_pass(self, queues: Any) -> int:
        """The measured drive's drain pass: every rig sample waiting, each through
        :meth:`_on_rig`; with none, block until one arrives (at most RIG_WAIT_S)."""
        got = 0
        for take, key in queues:
            on = self._on_status_taken if key == 'status' else self._on_rig
            while True:
                taken = take()
                if taken is None:
                    break
                on(key, taken[0], taken[1])
                got += 1
        if not got and self._running:
            self._rig_wait.wait(RIG_WAIT_S)
        return got

    def _on_rig(self, _key: Any, data: bytes, info: dict) -> None:
        """Measured drive (drain thread): one rig sample in, its twin sample out."""
        if self._trace is not None:
            taken_ns, cpu_ns = time.time_ns(), time.thread_time_ns()
        if not self._rig_rt:
            self._rig_rt = True
            rt = enter_realtime(self.cfg['realtime_priority'], 'sim_node rig-drive thread',
                                '_sim_rig_drive')
            if rt.refused:      # one call site per severity (rclpy refuses a second one)
                self.get_logger().warning(rt.message)
            elif rt.message:
                self.get_logger().info(rt.message)
        self.drive.rig_sample(time.monotonic())
        # the four fields it needs read from the CDR bytes (no message object: issue #23)
        sec, nsec, f = currents_cdr.read(data)
        stamp_ns = nanoseconds(sec, nsec)
        phase = f.flap_phase_rad
        if math.isfinite(phase):
            phase = (phase + self.cfg['rig_phase_offset_rad']) % TWO_PI
        rs = RigSample(stamp_ns, f.seq, phase, f.device_time_s, f.upstroke_raw_a,
                       f.downstroke_raw_a)
        with self._lock:
            diverged_before = self.measured.n.divergences
            sample = self.measured.step(rs, follow=False)   # follow() once it is out
            if self.measured.n.divergences != diverged_before:
                self.divergences += 1
                self.last_error = self.measured.last_event
                self._diverged.append(self.measured.last_event)
            if sample is None:
                return
            switched = self.drive.measured_sample(time.monotonic())
            overlap = stamp_ns <= self._last_pub_stamp_ns
            if overlap:
                self.measured_dropped += 1    # the command schedule already published there
            else:
                self._last_pub_stamp_ns = stamp_ns
        if switched:
            self.get_logger().info(
                f"measured drive: the twin follows the rig's crank from rig seq {rs.seq} "
                f"(one sample per rig sample, stamped as the rig's)")
        if not overlap:
            messages = self._cdr.fill(sample, stamp_ns)
            if self._trace is not None:
                stepped_ns, step_cpu_ns = time.time_ns(), time.thread_time_ns()
            self._publish_messages(messages)
            self.published += 1
            self.last_sample = sample
            got = info.get('received_timestamp') if isinstance(info, dict) else None
            out_ns = time.time_ns()
            if got and len(self._rig_delays) < 100000:     # arrival -> the sample out
                self._rig_delays.append((out_ns - got) * 1e-9)
            if got and self._trace is not None:
                self._trace.add(got, taken_ns, stepped_ns, out_ns,
                                time.thread_time_ns() - cpu_ns, step_cpu_ns - cpu_ns)
        with self._lock:
            self.measured.follow()      # the orbit follower's shadows: after the publish
            news = self._record.changed(self.measured)
        if news:            # a seq gap or a late search: on /diagnostics at once
            self._record_news.trigger()

    def _measured_active(self, now_ns: int) -> bool:
        """The rig's crank drives the twin now (:class:`DriveSwitch`). When the schedule takes
        over (one WARN): after a fallback it starts from the measured wing's state at the last
        crank angle and frequency, after the wait from rest."""
        with self._lock:
            d = self.drive.check(time.monotonic(), self._rig_publishers)
            if d.why is None:
                return d.rig_drives
            self.last_error = d.why
            self._k = 1
            if d.fallback:
                m = self.measured
                self._origin_ns = now_ns
                self.twin = self._new_twin(u0=m.wing.u, ud0=m.wing.ud)
                self.twin.schedule.start_at(0.0, m.crank.theta, m.crank.omega / TWO_PI)
                self._resume_command(0.0)
            else:
                self._origin_ns = self.get_clock().now().nanoseconds
        self.get_logger().warning(d.why)
        return False

    def _rig_publishers(self) -> int:
        return self._rig.node.count_publishers(self._rig_topic) if self._rig is not None else 0

    def _loop(self) -> None:
        rt = enter_realtime(self.cfg['realtime_priority'], 'sim_node publisher thread',
                            'sim_publisher')
        if rt.refused:          # one call site per severity (rclpy refuses a second one)
            self.get_logger().warning(rt.message)
        elif rt.message:
            self.get_logger().info(rt.message)
        clock = self.get_clock()
        lead_ns = int(round(self.cfg['compute_lead_s'] * 1e9))
        try:
            while self._running and self.context.ok():
                self._wake.clear()
                now = clock.now().nanoseconds
                if self._measured_active(now):
                    # the rig drives: look again when phase_timeout_s could have run out
                    # since its last crank angle (not every period: issue #23)
                    time.sleep(min(self.drive.recheck_in(time.monotonic(),
                                                         self._period_ns * 1e-9),
                                   MEASURED_CHECK_S))
                    continue
                target = self._origin_ns + self._k * self._period_ns   # after a hand-over
                sim_time = getattr(clock, 'ros_time_is_active', False)
                if now < target - (0 if sim_time else lead_ns):
                    if sim_time:
                        self._wake.wait(0.1)   # sim time may stand still (no /clock)
                    else:          # system time: a plain sleep is cheaper than a clock event
                        time.sleep(min((target - lead_ns - now) * 1e-9, 0.05))
                    continue       # re-read the clock
                self._tick(now, target)
        except Exception as exc:  # noqa: BLE001 - shutdown races end the loop, anything else fails
            if self._running and self.context.ok():
                self._fail(f'publisher thread stopped: {exc!r}')

    def _fail(self, why: str) -> None:
        """A work thread ended unexpectedly: ERROR on /diagnostics with the cause, one ERROR
        line, and the node exits non-zero (run_node returns ``exit_code``), so that batwing-run
        and launch report it."""
        if self._dead:
            return
        self._dead = why
        self.last_error = why
        self.exit_code = EXIT_WORKER_DIED
        print(f'[sim_node] {why}: exiting with status {EXIT_WORKER_DIED}', file=sys.stderr,
              flush=True)
        try:
            self._on_diagnostics()
        except Exception:  # noqa: BLE001 - best effort: the context may already be going
            pass
        self.context.try_shutdown()

    def _on_rig_error(self, exc: BaseException) -> bool:
        """The measured drive's drain thread failed: the node fails (never a quiet twin)."""
        if self._running and self.context.ok():
            self._fail(f'rig-drive thread stopped: {exc!r}')
        return False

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
            except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                why = f'the integration failed ({exc!r})'      # a state the model cannot take
            if why is not None:
                self._diverged.append(f'diverged at t {t:.3f} s: {why}')
                self._reset(self._diverged[-1], diverged=True)
                self._k = 1
                return
        held_s = 0.0
        if now_ns < target_ns:        # computed ahead (compute_lead_s): out at its time
            held_s = max(0.0, (target_ns - self.get_clock().now().nanoseconds) * 1e-9)
            if held_s:
                time.sleep(held_s)
        with self._lock:
            if self.drive.measured_on:
                return        # the rig's crank took over while this sample was computed
            self._last_pub_stamp_ns = target_ns
        self._publish(sample, target_ns)
        self._k += 1
        self.published += 1
        self.last_sample = sample
        with self._lock:          # after the publish: not in the sample's delay
            self.orbit_watch.observe(self.twin, t, sample)
        wall = time.monotonic()
        if self._last_wall is not None and len(self._wall_periods) < 100000:
            self._wall_periods.append(wall - self._last_wall)
        self._last_wall = wall
        elapsed_s = time.perf_counter() - start
        if len(self._delays) < 100000:        # published this long after the sample's time
            self._delays.append((now_ns - target_ns) * 1e-9 + elapsed_s)
        self.max_tick_s = max(self.max_tick_s, elapsed_s - held_s)

    def _publish(self, sample: Any, stamp_ns: int) -> None:
        """One twin sample on every sim topic, stamped stamp_ns."""
        self._publish_messages(self._cdr.fill(sample, stamp_ns))

    def _publish_messages(self, messages: tuple) -> None:
        """The five encoded messages of one twin sample (SampleCdr.fill), each on its topic."""
        joints, wrench, tip, currents, state = messages
        self.pub_joints.publish(joints)
        self.pub_wrench.publish(wrench)
        self.pub_tip.publish(tip)
        self.pub_currents.publish(currents)
        if self.pub_state is not None:
            self.pub_state.publish(state)

    def _on_diagnostics(self) -> None:
        s = self.last_sample
        st = DiagnosticStatus()
        st.name = 'sim_node: twin'
        st.hardware_id = 'batwing_twin'
        level, st.message = monitor.twin_health(s)
        if self._dead:
            level, st.message = monitor.ERROR, self._dead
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
        }
        m = self.measured.n
        values.update({
            'drive': self.cfg['drive'],
            'drive_now': self.drive.now_label,
            'measured_samples': str(m.samples_out), 'rig_samples_taken': str(m.samples_in),
            'rig_no_phase': str(m.no_phase), 'rig_gaps_bridged': str(m.gaps),
            'rig_samples_missing': str(m.samples_missing),
            'measured_restarts': str(m.restarts), 'rig_duplicates': str(m.duplicates),
            'measured_divergences': str(m.divergences),
            'measured_dropped_overlap': str(self.measured_dropped),
            'command_fallbacks': str(self.drive.fallbacks),
            'drive_stalls': str(self.drive.stalls),
            'drive_longest_stall_s': f'{self.drive.longest_stall_s:.3f}',
            'measured_last_event': self.measured.last_event,
        })
        if not self.drive.measured_on:       # the command schedule's orbit, watched
            values.update(self.orbit_watch.state.values())
        elif self.measured.follower is not None:     # the rig's orbit, followed
            values.update(self.measured.follower.state.values())
        rig_delays, self._rig_delays = self._rig_delays, []
        if rig_delays:
            d = sorted(rig_delays)
            values['twin_after_rig_p50_ms'] = f'{1e3 * d[len(d) // 2]:.3f}'
            values['twin_after_rig_p99_ms'] = (
                f'{1e3 * d[min(len(d) - 1, int(0.99 * len(d)))]:.3f}')
            values['twin_after_rig_max_ms'] = f'{1e3 * d[-1]:.3f}'

        periods, self._wall_periods = self._wall_periods, []
        delays, self._delays = self._delays, []
        values.update(monitor.timing_values(periods, delays, self._period_ns * 1e-9))
        values['samples_skipped'] = str(self.skipped)
        values['divergences'] = str(self.divergences)
        values.update(monitor.sample_values(s))
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        record = self._live_record_status()
        arr.status = [st] if record is None else [st, record]
        self.pub_diag.publish(arr)
        self.max_tick_s = 0.0

    def _on_record_news(self) -> None:
        if self._record.unsaid(self.measured):
            self._on_diagnostics()

    def _live_record_status(self) -> DiagnosticStatus | None:
        """The live record's status (batwing_sim.live_record), once it has an entry."""
        with self._lock:
            said = self._record.take(self.measured)
        if said is None:
            return None
        st = DiagnosticStatus()
        st.name, st.hardware_id = RECORD_STATUS, 'batwing_twin'
        st.level = bytes([monitor.OK])
        st.message, value = said
        st.values = [KeyValue(key=RECORD_KEY, value=value)]
        return st

    def close(self) -> None:
        """Stop and join the publisher thread; print the totals (the context may be gone)."""
        self._running = False
        if self._rig is not None:
            # the rig samples still queued each get their twin sample (a graph stopped in
            # order stops the driver first: its last samples are here), then the drain goes
            if self._rig.stop(timeout_s=1.0):
                try:
                    started = time.monotonic()
                    while self._rig.drain_once() and time.monotonic() - started < 2.0:
                        pass
                    self._on_diagnostics()     # the final counters and record: in the bag
                except Exception:  # noqa: BLE001 - the context may be going: stop as it is
                    pass
            self._rig.close()
        self.measured.close()
        self.orbit_watch.close()
        self._wake.set()
        self._thread.join(timeout=1.0)
        self._jump.unregister()
        self._save_trace()
        print(f'[sim_node] twin stopped after {self.published} samples (pid {os.getpid()})',
              file=sys.stderr, flush=True)


    def _save_trace(self) -> None:
        """The timing trace to timing_trace_path, once (a failed write is said, not raised)."""
        trace, self._trace = self._trace, None
        if trace is None:
            return
        try:
            path = trace.save(self.cfg['timing_trace_path'])
            said = f'timing trace of {trace.n} samples written to {path}'
            if trace.dropped:
                said += f' ({trace.dropped} later ones not kept)'
        except (OSError, ValueError) as exc:
            said = f'timing trace not written: {exc}'
        print(f'[sim_node] {said}', file=sys.stderr, flush=True)


def main(args: Any = None) -> int:
    return run_node(lambda: SimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
