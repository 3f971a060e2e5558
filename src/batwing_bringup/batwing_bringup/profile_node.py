"""flap_profile: publishes a flap-command profile on /batwing/flap_command.

The profile (parallel lists ``t_s``, ``frequency_hz``, ``ramp_s``, and ``stop_after_s``) comes
from config/main_job.yaml, the file that batwing-run and the launch file both use. The profile
clock starts once the nodes ``wait_for_nodes`` (driver_node and sim_node) listen, the rig's
link is up (``wait_for_rig_link``), the driver publishes the rig's samples (``wait_for_rig``:
driver_node is active; before that it refuses a flap command, and the first step would wait
for the next resend) and the twin publishes (``wait_for_twin``: driven by the rig's crank, it
publishes once the rig's samples reach it) and the recorder records (``wait_for_recorder``:
the bag then holds the flap from its first command, whoever started the graph: batwing-run,
the launch file, a rig host's driver), or after ``wait_timeout_s``; the
current command is re-sent every ``resend_period_s`` so a node that restarts picks it up.
Once started, the timer wakes only for that work: at the next step or resend (an idle profile
costs nothing; at 50 Hz it took 5 % of a core, issue #23). While
driver_node's stop latch is set (``RigStatus.stop_latched``: after /batwing/stop, its duty
guard or a watchdog trip) nothing is sent, said once in the log; once /batwing/arm clears it
the current command is resent (the latch's change wakes the timer at once). On shutdown
nothing is sent: driver_node stops the motors itself.

One clock: the node's ROS clock (``get_clock()``) times the profile, the waits, the resends and
the stamps, and drives the timer; with ``use_sim_time`` the profile follows /clock (a replay).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from batwing_bringup.job_lifecycle import sample_topics, unrecorded
from batwing_bringup.profile import FlapProfile, LatchGate, ProfileError, Step
from batwing_common import limits, topics
from batwing_common.node_main import run_node
from batwing_common.worker import diagnostics_publisher
from batwing_common.params import ParameterError, ParamSpec, declare_parameters

SPECS = (
    ParamSpec('t_s', [0.0, 5.0, 10.0], 'times of the profile steps from its start [s]'),
    ParamSpec('frequency_hz', [1.0, 2.0, 3.0], 'flapping frequency of each step [Hz]'),
    ParamSpec('ramp_s', [1.0, 1.0, 1.0], 'ramp duration to each step\'s frequency [s]'),
    ParamSpec('stop_after_s', 0.0, 'send enable=false this long after the start (0 = never)',
              min=0.0, max=1e6),
    ParamSpec('stop_ramp_s', 1.0, 'ramp to standstill at the stop [s]', min=0.0, max=60.0),
    ParamSpec('max_frequency_hz', limits.MAX_FREQUENCY_HZ,
              'refuse profiles above this frequency [Hz] (default: the rig firmware\'s limit)',
              min=0.1, max=50.0),
    ParamSpec('wait_for_nodes', ['driver_node', 'sim_node'],
              'start once these nodes subscribe to /batwing/flap_command ([""] = none)'),
    ParamSpec('wait_for_rig_link', True, 'and once /batwing/rig_status reports the link up'),
    ParamSpec('wait_for_rig', True,
              'and, when driver_node is among wait_for_nodes, once it publishes the rig\'s '
              'motor_currents (it is active: an inactive driver refuses flap commands)'),
    ParamSpec('wait_for_twin', True,
              'and, when sim_node is among wait_for_nodes, once the twin publishes '
              'sim/motor_currents (measured drive: once it follows the rig\'s samples)'),
    ParamSpec('wait_for_recorder', '',
              'and, if not empty, once this recorder node records flap_command and the sample '
              'topics of wait_for_nodes (batwing-run and the launch file set recorder_node when '
              'they record)'),
    ParamSpec('wait_timeout_s', 20.0, 'start anyway after this long [s]', min=0.0, max=600.0),
    ParamSpec('resend_period_s', 1.0, 're-send the current command this often (0 = never)',
              min=0.0, max=60.0),
    ParamSpec('period_s', 0.02, 'timer period while waiting to start; once started the timer '
              'wakes only at the next step or resend, at least this long apart [s]',
              min=0.001, max=1.0),
)


#: the longest the timer sleeps once the profile runs [s] (a clock that jumps is caught up)
MAX_SLEEP_S = 1.0


class FlapProfileNode(Node):
    """Timer -> FlapProfile.due -> FlapCommand."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('flap_profile', **kwargs)
        p = declare_parameters(self, SPECS)
        try:
            self.profile = FlapProfile.from_lists(p['t_s'], p['frequency_hz'], p['ramp_s'],
                                                  p['stop_after_s'], p['stop_ramp_s'],
                                                  p['max_frequency_hz'])
        except ProfileError as exc:
            raise ParameterError('t_s/frequency_hz/ramp_s', p['frequency_hz'], str(exc)) \
                from None
        from batwing_msgs.msg import FlapCommand

        from batwing_common.qos import COMMANDS
        self._cls = FlapCommand
        self._pub = self.create_publisher(FlapCommand, topics.FLAP_COMMAND, COMMANDS)
        diagnostics_publisher(self)   # an ERROR there if a callback fails (run_node)
        self._link_up = not p['wait_for_rig_link']
        self._gate = LatchGate()
        from batwing_msgs.msg import RigStatus

        from batwing_common.qos import STATUS
        self._status_sub = self.create_subscription(
            RigStatus, topics.RIG_STATUS, self._on_status, STATUS)
        # Streams waited for until the start (then dropped), each as the node that publishes
        # it. The driver publishes motor_currents once active: an inactive driver refuses a
        # flap command (a job without the twin started the profile at the link's UP, and its
        # first step waited for the next resend). The twin driven by the rig's crank publishes
        # once the rig's samples reach it: on two hosts, discovery across the link takes
        # seconds after sim_node subscribed to flap_command, and a profile started then flapped
        # the rig without its twin (the two-host test's twin began 2.7 s after the rig).
        self._waits: dict[str, Any] = {}       # what -> its subscription, until the start
        self._heard: set[str] = set()
        for wanted, node, topic, what in (
                ('wait_for_rig', 'driver_node', topics.MOTOR_CURRENTS, 'rig samples'),
                ('wait_for_twin', 'sim_node', topics.SIM_MOTOR_CURRENTS, 'twin samples')):
            if p[wanted] and node in p['wait_for_nodes']:
                self._waits[what] = self._wait_for_stream(topic, what)
        self._recorded = self._recorded_topics(p)
        self._p = p
        self._created = self._now_s()
        self._t0: float | None = None
        self._last_t = -1.0
        self._last_sent: Step | None = None
        self._last_send_time = 0.0
        self._timer = self.create_timer(p['period_s'], self._tick)

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _tick(self) -> None:
        now = self._now_s()
        if self._t0 is None:
            listening = {i.node_name for i in
                         self.get_subscriptions_info_by_topic(self._pub.topic_name)}
            missing = [n for n in self._p['wait_for_nodes'] if n and n not in listening]
            waited = now - self._created
            streams = [what for what in self._waits if what not in self._heard]
            unrec = (unrecorded(self, self._recorded, self._p['wait_for_recorder'],
                                self.get_namespace())
                     if self._recorded and not missing and not streams else [])
            if unrec:
                streams.append(f'{self._p["wait_for_recorder"]} recording {", ".join(unrec)}')
            ready = not missing and self._link_up and not streams
            if not ready and waited < self._p['wait_timeout_s']:
                return
            if not ready:
                without = [*missing, *([] if self._link_up else ['rig link']),
                           *streams]
                self.get_logger().warning(f'starting the profile after {waited:.1f} s without '
                                          f'{", ".join(without)}')
            for sub in self._waits.values():     # what it waited for is over
                self.destroy_subscription(sub)
            self._waits.clear()
            self._t0 = now
            self.get_logger().info(f'profile started after {waited:.1f} s: '
                                   f'{[(s.t_s, s.frequency_hz) for s in self.profile.steps]}')
        t = now - self._t0
        for step in self.profile.due(self._last_t, t):
            what = f'flap at {step.frequency_hz} Hz' if step.enable else 'stop'
            if self._gate.latched:
                self._last_sent = step      # the current command, sent once re-armed
                self.get_logger().info(f't={t:.2f} s: {what} not sent (stop latched)')
                continue
            self._send(step)
            self.get_logger().info(f't={t:.2f} s: {what} (ramp {step.ramp_s} s)')
        self._last_t = t
        period = self._p['resend_period_s']
        if period and self._last_sent is not None and not self._gate.latched and \
                now - self._last_send_time >= period:
            self._send(self._last_sent)
        self._sleep_until(self._next_work_s(t, now))

    def _next_work_s(self, t: float, now: float) -> float:
        """The node's clock time of its next work once started: the next profile step or the
        next resend (whichever first; inf when neither is ahead)."""
        assert self._t0 is not None
        ahead = [s.t_s for s in self.profile.all_steps() if s.t_s > t]
        nxt = self._t0 + min(ahead) if ahead else float('inf')
        period = self._p['resend_period_s']
        if period and self._last_sent is not None and not self._gate.latched:
            nxt = min(nxt, self._last_send_time + period)
        return nxt

    def _sleep_until(self, at_s: float) -> None:
        """The timer's next call at ``at_s`` (the node's clock) instead of every period_s:
        an idle profile wakes only for its work (issue #23: 5.6 % of a core at 50 Hz)."""
        delay = min(max(at_s - self._now_s(), self._p['period_s']), MAX_SLEEP_S)
        self._timer.timer_period_ns = int(delay * 1e9)
        self._timer.reset()

    def _recorded_topics(self, p: dict) -> list[str]:
        """What the recorder must record before the first step (none without a recorder)."""
        if not p['wait_for_recorder']:
            return []
        names = [topics.FLAP_COMMAND, *sample_topics(p['wait_for_nodes'])]
        return [self.resolve_topic_name(n) for n in names]

    def _wait_for_stream(self, topic: str, what: str) -> Any:
        from batwing_msgs.msg import MotorCurrents

        from batwing_common.qos import SAMPLES
        return self.create_subscription(MotorCurrents, topic,
                                        lambda _data: self._heard.add(what), SAMPLES, raw=True)

    def _on_status(self, msg: Any) -> None:
        if msg.link_state == msg.LINK_UP:
            self._link_up = True
        line = self._gate.update(msg.stop_latched)
        if line is not None and self._t0 is not None:
            self._sleep_until(0.0)      # latch set or cleared: the next tick at once
        if line is not None and self._gate.latched:
            self.get_logger().warning(line)
        elif line is not None:
            self.get_logger().info(line)

    def _send(self, step: Step) -> None:
        msg = self._cls(enable=step.enable, frequency_hz=step.frequency_hz, ramp_s=step.ramp_s)
        now = self.get_clock().now()
        msg.header.stamp = now.to_msg()
        self._pub.publish(msg)
        self._last_sent = step
        self._last_send_time = now.nanoseconds * 1e-9


def main(args: list[str] | None = None) -> int:
    return run_node(FlapProfileNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
