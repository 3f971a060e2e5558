"""sim_node: the digital twin on ROS, following /batwing/flap_command like the rig does.

A publishing thread paced by the node's clock (ROS time: with ``use_sim_time`` it sleeps with
``Clock.sleep_until``, otherwise with a plain sleep on the same system time) wakes at every
sample time t_k = t_0 + k / ``publish_rate_hz``, advances the twin to exactly t_k (RK4 at its
own ``dt_s``) and publishes the sample, stamped t_k, on /batwing/sim/{joint_states,
aero_wrench, tip, motor_currents, wing_state}. A late wake-up publishes the due samples at once
(no gaps; more than ``max_lag_s`` behind, it skips ahead and counts it). The executor runs the
flap-command subscription and the /diagnostics timer; a lock guards the twin. Flap commands act
at their arrival time. All physics is in the ROS-free :mod:`batwing_sim.twin`. (A thread rather
than an executor timer: the sample grid stays exact and the executor's per-callback overhead
stays off the 500-1000 Hz path.)
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from typing import Any

from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, ParamSpec, declare_parameters
from batwing_common.qos import COMMANDS, SAMPLES
from batwing_common.realtime import enter_realtime
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.node import Node
from rclpy.time import Time
from sensor_msgs.msg import JointState

from batwing_msgs.msg import FlapCommand, MotorCurrents, WingState

from batwing_sim import conversions, fast
from batwing_sim.params import ParamsError, load_params
from batwing_sim.schedule import ScheduleError
from batwing_sim.twin import DEFAULT_DT_S, Twin, TwinError

SPECS = (
    ParamSpec('publish_rate_hz', 500.0,
              'sample rate of every /batwing/sim topic [Hz] (default: the driver sample rate)',
              1.0, 5000.0),
    ParamSpec('dt_s', DEFAULT_DT_S,
              'RK4 step of the physics [s], independent of the publish rate (default: the '
              'largest within 1e-6 rad of a fine reference over two Table I cycles)',
              1e-6, 0.05),
    ParamSpec('params_file', '', 'wing parameter YAML (empty: the installed Table I)'),
    ParamSpec('joint_damping_n_m_s', 0.002,
              'viscous damping of the passive joints [N m s/rad] (Table I prints 0.0, read as '
              '2e-3: MODEL.md); negative: keep the parameter file value',
              -1.0, 10.0),
    ParamSpec('max_frequency_hz', 10.0, 'flap commands above this are refused [Hz]', 0.1,
              100.0),
    ParamSpec('frame_id', 'batwing_base', 'frame of the wrench, tip and wing state'),
    ParamSpec('command_topic', '/batwing/flap_command', 'FlapCommand input'),
    ParamSpec('diagnostics_period_s', 1.0, 'period of /diagnostics [s]', 0.05, 60.0),
    ParamSpec('publish_wing_state', True, 'also publish /batwing/sim/wing_state'),
    ParamSpec('max_lag_s', 0.5, 'further behind than this, skip ahead instead of catching up '
              '[s]', 0.001, 60.0),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the publisher thread, memory '
              'locked, short GIL switch interval (batwing_common.realtime; 0: off; needs '
              'CAP_SYS_NICE or an rtprio limit)', 0, 99),
    ParamSpec('max_clock_jump_s', 5.0,
              'a forward clock jump larger than this restarts the twin instead of '
              'integrating through it [s]', 0.01, 3600.0),
)


class SimNode(Node):
    """Wires parameters, a timer, one subscription and five publishers to a Twin."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('sim_node', **kwargs)
        p = declare_parameters(self, SPECS)
        self.cfg = p
        try:
            params = load_params(p['params_file'] or None)
            if p['joint_damping_n_m_s'] >= 0.0:
                params = params.with_(c_v_n_m_s=p['joint_damping_n_m_s'])
        except ParamsError as exc:
            raise ParameterError('params_file', p['params_file'], str(exc)) from None
        self.params = params
        fast.warm_up()
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = Twin(params, dt_s=p['dt_s'], t0_s=0.0,
                         max_frequency_hz=p['max_frequency_hz'])
        frame = p['frame_id']
        self._frame = frame
        self.pub_joints = self.create_publisher(JointState, '/batwing/sim/joint_states', SAMPLES)
        self.pub_wrench = self.create_publisher(WrenchStamped, '/batwing/sim/aero_wrench',
                                                SAMPLES)
        self.pub_tip = self.create_publisher(PointStamped, '/batwing/sim/tip', SAMPLES)
        self.pub_currents = self.create_publisher(MotorCurrents, '/batwing/sim/motor_currents',
                                                  SAMPLES)
        self.pub_state = (self.create_publisher(WingState, '/batwing/sim/wing_state', SAMPLES)
                          if p['publish_wing_state'] else None)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(FlapCommand, p['command_topic'], self._on_command, COMMANDS)
        self.create_timer(p['diagnostics_period_s'], self._on_diagnostics)
        self.published = 0
        self.commands = 0
        self.rejected = 0
        self.resets = 0
        self.last_error = ''
        self.max_tick_s = 0.0
        self.skipped = 0
        self.last_sample = None
        self._lock = threading.Lock()
        self._msgs = (JointState(), WrenchStamped(), PointStamped(), MotorCurrents(), WingState())
        self._period_ns = int(round(1e9 / p['publish_rate_hz']))
        self._k = 1
        self._wall_periods: list[float] = []
        self._delays: list[float] = []   # sample time -> its last publish returned [s]
        self._last_wall = None
        self._running = True
        self._thread = threading.Thread(target=self._loop, name='sim_publisher', daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"twin up: {p['publish_rate_hz']} Hz, dt {p['dt_s']} s, damping "
            f'{params.c_v_n_m_s} N m s/rad, params {p["params_file"] or "Table I"}')

    def _now_s(self) -> float:
        return (self.get_clock().now().nanoseconds - self._origin_ns) * 1e-9

    def _reset(self, why: str) -> None:
        """The clock jumped (bag loop, sim restart): start the twin again from rest."""
        self.resets += 1
        self.last_error = why
        self.get_logger().warning(why + ': twin restarted from rest')
        self._origin_ns = self.get_clock().now().nanoseconds
        self.twin = Twin(self.params, dt_s=self.cfg['dt_s'], t0_s=0.0,
                         max_frequency_hz=self.cfg['max_frequency_hz'])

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

    def _loop(self) -> None:
        rt = enter_realtime(self.cfg['realtime_priority'], 'sim_node publisher thread',
                            'sim_publisher')
        if rt.message:
            (self.get_logger().warning if rt.refused else self.get_logger().info)(rt.message)
        clock = self.get_clock()
        try:
            while self._running and self.context.ok():
                target = self._origin_ns + self._k * self._period_ns
                now = clock.now().nanoseconds
                if now < target:
                    if getattr(clock, 'ros_time_is_active', False):
                        clock.sleep_until(Time(nanoseconds=target, clock_type=clock.clock_type),
                                          self.context)
                    else:          # system time: a plain sleep is cheaper than a clock event
                        time.sleep(min((target - now) * 1e-9, 0.05))
                    continue       # re-read the clock (woken by a time jump or shutdown)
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
            if now_ns - target_ns > self.cfg['max_lag_s'] * 1e9:
                k_now = (now_ns - self._origin_ns) // self._period_ns
                self.skipped += int(k_now - self._k)
                self.last_error = (f'{int(k_now - self._k)} samples skipped: '
                                   f'{(now_ns - target_ns) * 1e-9:.3f} s behind')
                self.get_logger().warning(self.last_error, throttle_duration_sec=5.0)
                self._k = int(k_now)
                target_ns = self._origin_ns + self._k * self._period_ns
                t = (target_ns - self._origin_ns) * 1e-9
            sample = self.twin.advance_to(t)
        stamp = conversions.stamp(target_ns)
        efforts = conversions.joint_efforts(sample, self.params.ratio_3, self.params.ratio_4)
        m = self._msgs
        self.pub_joints.publish(conversions.joint_state(sample, stamp, efforts, m[0]))
        self.pub_wrench.publish(conversions.aero_wrench(sample, stamp, self._frame, m[1]))
        self.pub_tip.publish(conversions.tip_point(sample, stamp, self._frame, m[2]))
        self.pub_currents.publish(conversions.motor_currents(sample, stamp, m[3]))
        if self.pub_state is not None:
            self.pub_state.publish(conversions.wing_state(sample, stamp, self._frame, m[4]))
        self._k += 1
        self.published += 1
        self.last_sample = sample
        wall = time.monotonic()
        if self._last_wall is not None and len(self._wall_periods) < 100000:
            self._wall_periods.append(wall - self._last_wall)
        self._last_wall = wall
        tick_s = time.perf_counter() - start
        if len(self._delays) < 100000:
            self._delays.append((now_ns - target_ns) * 1e-9 + tick_s)
        self.max_tick_s = max(self.max_tick_s, tick_s)

    def _on_diagnostics(self) -> None:
        s = self.last_sample
        st = DiagnosticStatus()
        st.name = 'sim_node: twin'
        st.hardware_id = 'batwing_twin'
        ok = s is None or (math.isfinite(float(s.q[1])) and s.residual < 1e-6)
        st.level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        st.message = 'running' if ok else 'constraint residual or state out of bounds'
        if s is not None and not s.running:
            st.message = 'idle (no flap command)' if ok else st.message
        values = {
            'sim_time_s': f'{self.twin.time_s:.6f}', 'samples_published': str(self.published),
            'commands_accepted': str(self.commands), 'commands_rejected': str(self.rejected),
            'clock_resets': str(self.resets), 'dt_s': repr(self.cfg['dt_s']),
            'publish_rate_hz': repr(self.cfg['publish_rate_hz']),
            'max_tick_ms': f'{1e3 * self.max_tick_s:.3f}', 'last_error': self.last_error,
        }
        periods, self._wall_periods = self._wall_periods, []
        if periods:
            jit = sorted(abs(d - self._period_ns * 1e-9) for d in periods)
            values['publish_jitter_p99_ms'] = f'{1e3 * jit[int(0.99 * (len(jit) - 1))]:.3f}'
            values['publish_jitter_max_ms'] = f'{1e3 * jit[-1]:.3f}'
        delays, self._delays = sorted(self._delays), []
        if delays:   # how late each sample went out after its sample time (wake-up + tick)
            values['publish_delay_p50_ms'] = f'{1e3 * delays[len(delays) // 2]:.3f}'
            values['publish_delay_p99_ms'] = f'{1e3 * delays[int(0.99 * (len(delays) - 1))]:.3f}'
        values['samples_skipped'] = str(self.skipped)
        if s is not None:
            values.update({'frequency_hz': f'{s.frequency_hz:.4f}',
                           'q2_rad': f'{float(s.q[1]):.6f}',
                           'shoulder_torque_n_m': f'{float(s.lagrange[0]):.6f}',
                           'constraint_residual': f'{s.residual:.3e}'})
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.pub_diag.publish(arr)
        self.max_tick_s = 0.0

    def close(self) -> None:
        """Stop and join the publisher thread; print the totals (the context may be gone)."""
        self._running = False
        self._thread.join(timeout=1.0)
        print(f'[sim_node] twin stopped after {self.published} samples (pid {os.getpid()})',
              file=sys.stderr, flush=True)


def main(args: Any = None) -> int:
    return run_node(lambda: SimNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
