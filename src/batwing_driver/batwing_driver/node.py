"""driver_node: the rig's serial link on the ROS graph.

Wires :class:`batwing_driver.link.SerialLink` (its own reader thread) and
:class:`batwing_driver.supervisor.MotorSupervisor` (the motor safety, ROS-free) to the topics
(relative names; the full names below are those in the ``batwing`` namespace that the launch
file and batwing-run set: by hand ``driver_node --ros-args -r __ns:=/batwing``):

- publishes ``/batwing/motor_currents`` (batwing_msgs/MotorCurrents, one per device sample,
  from the reader thread: calibrated currents, the Butterworth low-pass designed by
  batwing_common.filters stepped per sample, stamps from the device clock mapping),
  ``/batwing/rig_status`` (batwing_msgs/RigStatus, ``status_rate_hz``) and ``/diagnostics``;
- subscribes ``/batwing/flap_command``: coalesced (the latest wins) and forwarded at most
  ``command_rate_hz`` times a second; checked, refused, NACK-handled by the supervisor;
- serves ``/batwing/stop`` (std_srvs/Trigger): SetEnable(false) at once, and the stop latches
  (enabling commands refused) until ``/batwing/arm`` (std_srvs/Trigger).

A managed (lifecycle) node, as transport_drivers' serial_bridge_node and ros2_control's
components (rclpy.lifecycle; ``ros2 lifecycle set /batwing/driver_node configure``):

- *configure* opens the link (``port`` empty: starts the hardware-free rig, ``batwing-fake-rig``,
  as a child process and uses its pseudo-terminal), waits for the device's hello (firmware and
  protocol identified; ``board_boot_s`` covers a board that resets when its port is opened),
  checks the sample rate the device runs against ``sample_rate_hz``; FAILURE (port closed,
  back to unconfigured) if the device does not answer within ``configure_timeout_s``;
- *activate* publishes /batwing/motor_currents and accepts flap commands (and /batwing/arm);
- *deactivate* ramps the motors to a stop (at ``max_ramp_rate_hz_per_s``), disarms them and
  latches the stop (after a later activate, /batwing/arm before enabling commands);
- *cleanup* and *shutdown* stop the motors and close the port (and the rig);
- a fault (an exception in a transition, the link's reader fault while configured) goes
  through ErrorProcessing: motors off, port closed, unconfigured.

RigStatus and /diagnostics are published in every state (the link's view: DOWN while
unconfigured; diagnostics ``lifecycle_state``). ``autostart`` (default true) configures and
activates at start-up and retries configure every second until it succeeds (``ros2 run``
active at once); the launch file and batwing-run start it with ``autostart:=false`` and drive
the transitions. ``close()`` stops the motors, the reader thread and the child.

One clock, the node's ROS clock (system time: ``use_sim_time`` is refused): the link maps the
device time onto it, RigStatus and /diagnostics are stamped from it; ``time.monotonic()`` only
for the supervisor's durations. Tunable (DRIVER.md): ``lowpass_cutoff_hz`` (retuned by the
reader thread, state carried over) and the flap limits (MotorSupervisor.set_limits).
"""

from __future__ import annotations

import collections
import os
import sys
import threading
import time

from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from batwing_common import limits, topics
from batwing_common.filters import SampleLowPass, design_lowpass
from batwing_common.kworkers import KworkerBoost
from batwing_common.node_main import run_node, stop_requested
from batwing_common.worker import worker_died
from batwing_common.params import ParameterError, declare_parameters
from batwing_common.qos import COMMANDS, SAMPLES, STATUS, with_depth
from batwing_driver.commands import nack_report
from batwing_driver.config import DriverConfig, MAX_CUTOFF_FRACTION, PARAMS
from batwing_driver.link import (EventKind, LinkConfig, LinkEvent, LinkState, LinkStats,
                                 SerialLink, TimedSample)
from batwing_driver.supervisor import LinkView, MotorSupervisor, PublicationGaps

__all__ = ['DriverConfig', 'DriverNode', 'PARAMS', 'main']
#: History of the command subscription: bursts ride in it; the supervisor coalesces them.
_COMMAND_DEPTH = 100
KWORKER_RESCAN_S = 5.0    # the kernel starts and retires tty workers; new ones are raised too
HOLD_S = 2.0             # autostart: samples held between configure and activate, at most
AUTOSTART_RETRY_S = 1.0  # autostart: configure retried this often until it succeeds
_SIM_TIME_REFUSAL = ('false: driver_node stamps every message from the device clock (mapped '
                     'to host time), never from /clock')


class ConfigureError(RuntimeError):
    """configure could not bring the link up (FAILURE: back to unconfigured)."""


class DriverNode(LifecycleNode):
    """See the module docstring."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__('driver_node', **kwargs)  # type: ignore[arg-type]
        from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger

        from batwing_driver.conversions import RigCurrents

        if self.get_parameter('use_sim_time').value:     # before anything is started
            raise ParameterError('use_sim_time', True, _SIM_TIME_REFUSAL)
        self.cfg = DriverConfig.from_params(declare_parameters(self, PARAMS, self._on_change))
        # added last, so it runs first (rclpy calls the latest callback first): its reason
        # (the device clock) is the one a user sees, before batwing_common's general refusal
        self.add_on_set_parameters_callback(self._on_set_parameters)
        cfg = self.cfg
        self._currents = RigCurrents()     # the published samples, as CDR bytes
        self._filter: SampleLowPass | None = None
        self._filter_rate = 0
        self._filter_asked_hz = cfg.lowpass_cutoff_hz
        self._rig = None
        self._closed = False
        self._inactive_commands = 0
        self._gaps = PublicationGaps()
        self.exit_code = 0               # EXIT_WORKER_DIED once the reader or the rig died
        self.worker_error = ''
        self._wing_events: dict[str, int] = {}
        self._carried_latch = ''        # a stop latch kept across re-configurations
        # autostart: the samples between configure and its activate (a few ms), held and
        # published first, so that the first connection loses none (at most HOLD_S of them)
        self._held: collections.deque | None = None
        self._hold_lock = threading.Lock()
        qos = with_depth(SAMPLES, cfg.samples_qos_depth) if cfg.samples_qos_depth > 0 else SAMPLES
        # Publishers first: subscribers discover them while the rig starts, so that they
        # get the first samples.
        self.pub_currents = self.create_publisher(MotorCurrents, topics.MOTOR_CURRENTS, qos)
        self.pub_status = self.create_publisher(RigStatus, topics.RIG_STATUS, STATUS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.port = cfg.port          # the hardware-free rig's pty once configured
        self.link: SerialLink | None = None
        self.sup: MotorSupervisor | None = None
        self._active = False
        self._fault = ''                  # a fault seen while configured (ErrorProcessing)
        self._last_error = ''             # why the last configure failed, or the last fault
        self._reported: set[str] = set()  # configure failures already logged (autostart)
        self._kworkers: KworkerBoost | None = None
        self._kworker_timer = None
        self.sub_command = self.create_subscription(
            FlapCommand, topics.FLAP_COMMAND, self._on_command,
            with_depth(COMMANDS, _COMMAND_DEPTH))
        self.create_service(Trigger, topics.STOP, self._on_stop)
        self.create_service(Trigger, topics.ARM, self._on_arm)
        self.create_timer(1.0 / cfg.status_rate_hz, self._on_status_timer)
        # only while a coalesced command waits: an idle executor never takes the GIL from
        # the reader thread (a 50 Hz timer did, every 20 ms)
        self._command_timer = self.create_timer(1.0 / cfg.command_rate_hz, self._flush_command)
        self._command_timer.cancel()
        self.create_timer(1.0, self._on_diag_timer)
        self._autostart_timer = None
        if cfg.autostart:
            self._autostart()
            bad = getattr(self, '_parameter_error', None)
            if bad is not None:
                raise bad                # a bad fake_rig_args: exit 2, as before

    # ---------------------------------------------------------------- lifecycle
    def lifecycle_state(self) -> str:
        """The lifecycle state's label (unconfigured, inactive, active, finalized, ...)."""
        return self._state_machine.current_state[1]

    def _autostart(self) -> None:
        """autostart: configure and activate; configure retried every AUTOSTART_RETRY_S
        while it fails (a missing port, a silent device) or after a fault."""
        state = self.lifecycle_state()
        if state == 'unconfigured':
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                if getattr(self, '_parameter_error', None) is None and \
                        self._autostart_timer is None:
                    self._autostart_timer = self.create_timer(AUTOSTART_RETRY_S,
                                                              self._autostart)
                return
            state = self.lifecycle_state()
        if state == 'inactive':
            self.trigger_activate()
        if self.lifecycle_state() == 'active' and self._autostart_timer is not None:
            self._autostart_timer.cancel()
            self.destroy_timer(self._autostart_timer)
            self._autostart_timer = None

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Open the link (and the hardware-free rig), identify the firmware, check the rate."""
        try:
            self._open()
        except ConfigureError as exc:
            self._close_link()
            self._last_error = str(exc)
            if str(exc) not in self._reported:   # autostart retries: once per reason
                self._reported.add(str(exc))
                self.get_logger().warning(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        except ParameterError as exc:
            self._close_link()
            self._parameter_error = exc
            self._last_error = str(exc)
            self.get_logger().error(f'configure failed: {exc}')
            return TransitionCallbackReturn.FAILURE
        except Exception as exc:  # noqa: BLE001 - rclpy would swallow it: say it, then ERROR
            self._last_error = f'configure raised {exc!r}'
            self.get_logger().error(self._last_error)
            return TransitionCallbackReturn.ERROR
        self._reported.clear()
        self._last_error = ''
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._fault:
            return TransitionCallbackReturn.ERROR
        with self._hold_lock:
            self._active = True           # the reader publishes what it held, then goes on
        self.get_logger().info(f'active: publishing motor_currents, accepting flap commands'
                               f'{self._latch_note()}')
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Ramp the motors to a stop, disarm them, latch the stop; ERROR on a fault."""
        self._active = False
        self._command_timer.cancel()
        if self._fault:
            return TransitionCallbackReturn.ERROR        # on_error: motors off, port closed
        try:
            stopped = self._ramp_to_stop()
        except Exception as exc:  # noqa: BLE001
            self._fault = f'deactivate raised {exc!r}'
            return TransitionCallbackReturn.ERROR
        if not stopped:
            self._fault = 'deactivate: the device did not report its motors off'
            return TransitionCallbackReturn.ERROR
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._fault:
            return TransitionCallbackReturn.ERROR
        self._close_link()
        self.get_logger().info(f'cleaned up: {self.port or "port"} closed')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._close_link()
        self.get_logger().info('shut down: motors off, port closed')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """ErrorProcessing: motors off, port closed; back to unconfigured."""
        self._active = False
        why = self._fault or self._last_error or 'a transition failed'
        self._close_link()
        self._carried_latch = self._carried_latch or f'a fault ({why})'
        self._last_error = f'fault ({why}): motors off, port closed, unconfigured'
        self._fault = ''
        self.get_logger().error(self._last_error)
        if self.cfg.autostart and self._autostart_timer is None and \
                getattr(self, '_parameter_error', None) is None:
            self._autostart_timer = self.create_timer(AUTOSTART_RETRY_S, self._autostart)
        return TransitionCallbackReturn.SUCCESS

    def _fault_check(self) -> None:
        """A fault seen while configured (status timer): through ErrorProcessing."""
        if not self._fault:
            return
        state = self.lifecycle_state()
        if state == 'active':
            self.trigger_deactivate()       # ERROR -> on_error
        elif state == 'inactive':
            self.trigger_cleanup()          # ERROR -> on_error

    def _latch_note(self) -> str:
        s = self.sup.snapshot() if self.sup is not None else None
        return ('' if s is None or not s.latched else
                f' (the stop is latched: {s.latch_reason}; /batwing/arm re-arms)')

    def _open(self) -> None:
        """configure's work: the rig, the link, the hello, the checks (ConfigureError)."""
        cfg = self.cfg
        port = cfg.port
        if not port:
            port = self._start_fake_rig()
        self.port = port
        if not os.path.exists(port):
            raise ConfigureError(f'device path {port} does not exist (unplugged, or a wrong '
                                  f'port?): link DOWN' + (
                                      f', configure retried every {AUTOSTART_RETRY_S:g} s'
                                      if cfg.autostart else ''))
        self.link = link = SerialLink(
            LinkConfig(port=port, baud=cfg.baud, heartbeat_period_s=cfg.heartbeat_period_s,
                       silence_timeout_s=cfg.silence_timeout_s,
                       sample_rate_hz=cfg.sample_rate_hz, boot_s=cfg.board_boot_s,
                       realtime_priority=cfg.realtime_priority),
            on_samples=self._on_samples, on_event=self._on_link_event, clock=self._now_s,
            on_nack=self._on_nack, on_died=self._on_reader_died)
        self.sup = MotorSupervisor(cfg.limits, cfg.max_duty, port, link.send,
                                   link.next_cmd_seq, self._link_view, self._log,
                                   min_interval_s=1.0 / cfg.command_rate_hz)
        if self._carried_latch:          # from the previous configuration (_close_link)
            self.sup.latch(self._carried_latch)
            self._carried_latch = ''
        if cfg.kworker_priority and self._kworkers is None:
            self._kworkers = KworkerBoost(cfg.kworker_priority)
            report = self._kworkers.apply()
            if report.refused:  # one call site per severity (rclpy refuses a second one)
                self.get_logger().warning(report.message)
            else:
                self.get_logger().info(report.message)
            if not report.refused:      # the kernel starts new workers as its load asks
                self._kworker_timer = self.create_timer(KWORKER_RESCAN_S,
                                                        self._kworkers.apply)
        with self._hold_lock:
            self._held = (collections.deque(maxlen=int(HOLD_S * cfg.sample_rate_hz))
                          if cfg.autostart else None)
        link.start()
        deadline = time.monotonic() + cfg.configure_timeout_s
        hello = None
        while time.monotonic() < deadline:
            hello = link.hello()
            if link.is_up() and hello is not None and \
                    hello.sample_rate_hz == cfg.sample_rate_hz:
                break
            if stop_requested():     # SIGINT/SIGTERM during configure: exit within 2 s
                raise ConfigureError('a stop signal came during configure')
            time.sleep(0.01)         # configure blocks its caller, as a transition does
        else:
            stats = link.stats()
            if stats.state == LinkState.UP and hello is not None:
                raise ConfigureError(
                    f'{port}: the device runs {hello.sample_rate_hz} Hz, not sample_rate_hz '
                    f'{cfg.sample_rate_hz} ({stats.last_error or "no reason given"})')
            raise ConfigureError(
                f'no hello from {port} within configure_timeout_s {cfg.configure_timeout_s:g}'
                f' s (link {stats.state.name}; {stats.last_error or "nothing received"})')
        if cfg.limits.max_frequency_hz > limits.MAX_FREQUENCY_HZ:
            self.get_logger().warning(
                f'max_frequency_hz {cfg.limits.max_frequency_hz:g} is above the firmware\'s '
                f'{limits.MAX_FREQUENCY_HZ:g} Hz: the device refuses (NACKs) commands above it '
                'and stops the motors')
        self.get_logger().info(
            f'configured: driver on {port}{" (hardware-free rig)" if self._rig else ""}: '
            f'firmware {hello.firmware_version!r}, protocol {hello.protocol_version}, '
            f'{hello.sample_rate_hz} Hz, low-pass {cfg.lowpass_cutoff_hz} Hz order '
            f'{cfg.lowpass_order}, limits {cfg.limits.max_frequency_hz} Hz, '
            f'{cfg.limits.max_ramp_rate_hz_per_s} Hz/s, duty {cfg.max_duty}, commands '
            f'<= {cfg.command_rate_hz:g}/s')

    def _on_nack(self, nack: object, refused: object) -> None:
        sup = self.sup
        if sup is not None:
            sup.nack(nack_report(nack, refused), time.monotonic())  # type: ignore[arg-type]

    def _ramp_to_stop(self) -> bool:
        """deactivate: the motors ramped to 0 Hz at max_ramp_rate_hz_per_s, disarmed, the
        stop latched; True once the device reports them off (or there is no device)."""
        from batwing_driver.commands import CommandRequest
        sup, link = self.sup, self.link
        if sup is None or link is None:
            return True
        snap = sup.snapshot()
        ramp_s = 0.0
        if snap.armed and snap.commanded_hz > 0.0:
            ramp_s = min(65.0, snap.commanded_hz / sup.limits.max_ramp_rate_hz_per_s)
            ramp_s = ramp_s if ramp_s >= 1e-3 else 0.0
        if snap.armed or (link.stats().status is not None and link.stats().status.enabled):
            sup.command(CommandRequest(False, 0.0, ramp_s), time.monotonic())
        deadline = time.monotonic() + ramp_s + 2.0
        while True:
            now = time.monotonic()
            sup.tick(now)
            st = link.stats()
            off = not sup.snapshot().armed and (st.state != LinkState.UP or st.status is None
                                                or not st.status.enabled)
            if off or now > deadline:
                break
            time.sleep(0.01)
        sup.latch('driver_node deactivated')
        self.get_logger().info(
            f'deactivated: motors ramped to a stop over {ramp_s:.2f} s and disarmed; stop '
            f'latched (after activate, /batwing/arm re-arms)' if off else
            'deactivate: no report of the motors off from the device')
        if not off:
            from batwing_driver import protocol as proto
            link.send(proto.SetEnable(cmd_seq=link.next_cmd_seq(), enable=False))
        return off

    def _close_link(self) -> None:
        """Motors off (SetEnable false), the reader stopped, the port and the rig closed."""
        self._active = False
        link, self.link = self.link, None
        sup, self.sup = self.sup, None
        if sup is not None:
            # the stop latch outlives the supervisor: a latched stop, or motors that were
            # armed when the link was closed (a fault, a cleanup), latch the next one too, so
            # that no re-configure (autostart's retry after a fault, a lifecycle cycle) lets a
            # resent enabling command restart them without /batwing/arm (DRIVER.md)
            snap = sup.snapshot()
            if snap.latched:
                self._carried_latch = snap.latch_reason
            elif snap.armed:
                self._carried_latch = 'the link was closed while the motors were armed'
        if link is not None:
            link.close(stop_motors=True)
        rig, self._rig = self._rig, None
        if rig is not None:
            rig.stop(timeout_s=1.0)       # and its temporary directory
        if self._kworker_timer is not None:
            self._kworker_timer.cancel()
            self.destroy_timer(self._kworker_timer)
            self._kworker_timer = None
        if self._kworkers is not None:
            self._kworkers.restore()
            self._kworkers = None
        self.port = self.cfg.port

    # ---------------------------------------------------------------- parameters, rig
    def _now_s(self) -> float:
        """The node clock [s] (the one clock of every stamp)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_change(self, changes: dict) -> None:
        """Tunable parameters (batwing_common.params): checked here, applied, or ValueError."""
        cfg = self.cfg.retuned(changes)        # the cutoff below Nyquist
        flap_limits = {k: v for k, v in changes.items()
                       if k in ('max_frequency_hz', 'max_ramp_rate_hz_per_s', 'max_duty')}
        if flap_limits and self.sup is not None:
            self.sup.set_limits(**flap_limits)  # at most the start-up values
        self.cfg = cfg                         # the reader thread retunes its filter
        self.get_logger().info(f'retuned: {changes}')

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        for p in params:
            if p.name == 'use_sim_time' and p.value:
                return SetParametersResult(successful=False,
                                           reason=f'use_sim_time must stay {_SIM_TIME_REFUSAL}')
        return SetParametersResult(successful=True)

    def _start_fake_rig(self) -> str:
        from batwing_driver.rig_process import (fake_rig_args, fake_rig_command,
                                                RigControlError, RigProcess)
        cfg = self.cfg
        try:
            command = fake_rig_command()    # batwing_rig's executable, started, not imported
        except RigControlError as exc:
            raise ParameterError('port', '', f'a serial device ({exc})') from None
        args = fake_rig_args(cfg.sample_rate_hz, cfg.max_duty, cfg.fake_rig_args,
                             self.get_parameter('plant_set').value, backend=cfg.rig_backend,
                             max_rate_hz=limits.MAX_SAMPLE_RATE_HZ)
        try:
            # The banner comes once the rig is ready to answer (its numba kernels compiled
            # or loaded: a minute on a fresh clone's first start; the simavr backend may
            # first build the firmware and the harness, cached).
            self._rig = RigProcess(args, executable=command, timeout_s=120.0,
                                   temp_directory=True, cancelled=stop_requested)
        except RigControlError as exc:
            if stop_requested():       # SIGINT/SIGTERM while the rig started: exit in 2 s
                raise ConfigureError('a stop signal came while the rig started') from None
            raise ParameterError('fake_rig_args', ' '.join(cfg.fake_rig_args),
                                 f'arguments batwing-fake-rig accepts ({exc})') from None
        return self._rig.port

    # ---------------------------------------------------------------- reader thread
    def _design_filters(self, rate_hz: int) -> None:
        cfg = self.cfg
        # the configured rate's cutoff is checked (config._check_cutoff); a device running
        # another rate gets at most MAX_CUTOFF_FRACTION of its rate (diagnostics: in force)
        cutoff = min(cfg.lowpass_cutoff_hz, MAX_CUTOFF_FRACTION * rate_hz)
        design = design_lowpass(cutoff, float(rate_hz), cfg.lowpass_order)
        # the analysis' design, stepped per sample (== StreamingLowPass, tested).
        if self._filter is not None and rate_hz == self._filter_rate:
            self._filter.retune(design)         # a new cutoff: the state carried over
        else:
            self._filter = SampleLowPass(design, channels=2)
        self._filter_asked_hz = cfg.lowpass_cutoff_hz
        self._filter_rate = rate_hz
        self._filter_cutoff = cutoff

    def _on_samples(self, samples: list[TimedSample]) -> None:
        """Calibrate, filter and publish a chunk of a read's samples (in the link's thread)."""
        link = self.link
        if self._closed or link is None or not self.context.ok():
            return                        # shutting down
        with self._hold_lock:
            if not self._active:
                if self._held is not None:     # autostart: configured, activate follows
                    self._held.extend(samples)
                return                    # inactive: nothing published
            if self._held:                # activated: the samples since configure first
                samples = list(self._held) + list(samples)
            self._held = None
        cfg = self.cfg
        hello = link.hello()
        rate = hello.sample_rate_hz if hello is not None else cfg.sample_rate_hz
        if (self._filter is None or rate != self._filter_rate
                or cfg.lowpass_cutoff_hz != self._filter_asked_hz):
            self._design_filters(rate)
        lowpass = self._filter.step  # type: ignore[union-attr]
        off, gain = cfg.current_offset_counts, cfg.current_a_per_count
        cutoff, order = float(self._filter_cutoff), cfg.lowpass_order
        fill, publish = self._currents.fill, self.pub_currents.publish
        for ts in samples:
            s = ts.sample
            up = (s.adc_up - off) * gain
            down = (s.adc_down - off) * gain
            fup, fdown = lowpass((up, down))
            try:
                publish(fill(ts, up, down, fup, fdown, cutoff, order))
            except Exception:  # noqa: BLE001 - rclpy raises RCLError once shut down
                if self.context.ok():
                    raise
                return

    def _on_link_event(self, event: LinkEvent) -> None:
        sup = self.sup
        if sup is not None:
            sup.link_event(event)
        log = self.get_logger()
        kind = event.kind
        if kind == EventKind.FAULT and sup is not None:
            self._fault = event.message      # the status timer takes it to ErrorProcessing
        if kind == EventKind.NACK:
            return      # reported by the supervisor (on_nack), with the command named
        if kind in (EventKind.CONNECTED, EventKind.INFO) or (
                kind == EventKind.STATE and event.state in (LinkState.UP,
                                                            LinkState.CONNECTING)):
            log.info(event.message)
        elif kind == EventKind.FAULT:
            log.error(event.message)
        elif kind in (EventKind.STATE, EventKind.RESET):
            log.warning(event.message)
        else:
            log.warning(event.message, throttle_duration_sec=1.0)

    # ---------------------------------------------------------------- executor callbacks
    def _log(self, level: str, line: str) -> None:
        log = self.get_logger()      # one call site per severity (rclpy requires it)
        if level == 'warning':       # the supervisor's two levels (supervisor.Log)
            log.warning(line)
        else:
            log.info(line)

    def _link_view(self) -> LinkView:
        stats = self.link.stats() if self.link is not None else LinkStats()
        return LinkView(stats.state, stats.status, stats.watchdog_trips)

    def _on_command(self, msg: object, info: dict) -> None:
        from batwing_driver.conversions import command_request
        self._gaps.observe(info.get('publication_sequence_number'),
                           self.sub_command.get_publisher_count())
        sup = self.sup
        if not self._active or sup is None:
            self._inactive_commands += 1
            self.get_logger().warning(
                f'flap command refused: driver_node is {self.lifecycle_state()}, not active '
                f'(ros2 lifecycle set /batwing/driver_node activate)', throttle_duration_sec=5.0)
            return
        sup.command(command_request(msg), time.monotonic())  # type: ignore[arg-type]
        if sup.waiting and self._command_timer.is_canceled():
            self._command_timer.reset()

    def _flush_command(self) -> None:
        if self.sup is None or not self.sup.flush(time.monotonic()):
            self._command_timer.cancel()

    def _on_stop(self, request: object, response: object) -> object:
        if self.sup is None or self.link is None:
            response.success = False  # type: ignore[attr-defined]
            response.message = (f'driver_node is {self.lifecycle_state()}: the port is '  # type: ignore
                                'closed, nothing to stop (a board is disarmed on every '
                                'connection; its watchdog stops it without heartbeats)')
            return response
        sent = self.sup.stop(time.monotonic(), f'{topics.full(topics.STOP)} called')
        response.success = sent  # type: ignore[attr-defined]
        response.message = ((f'SetEnable(false) sent to {self.port}' if sent else  # type: ignore
                             f'link {self.link.state.name}: nothing sent; the device watchdog '
                             'stops the motors without heartbeats') +
                            '; stop latched: call /batwing/arm to allow enabling commands')
        return response

    def _on_arm(self, request: object, response: object) -> object:
        if not self._active or self.sup is None:
            response.success = False  # type: ignore[attr-defined]
            response.message = (f'driver_node is {self.lifecycle_state()}, not active: '  # type: ignore
                                'activate it first')
            return response
        response.success, response.message = True, self.sup.arm(time.monotonic())  # type: ignore
        return response

    def _on_status_timer(self) -> None:
        from batwing_driver.conversions import rig_status
        self._fault_check()
        sup, link = self.sup, self.link
        if sup is not None:
            sup.tick(time.monotonic())
        stats = link.stats() if link is not None else LinkStats()
        s = sup.snapshot() if sup is not None else None
        msg = rig_status(stats, self._now_s(), self.port, self._rig is not None or
                         not self.cfg.port, s.commanded_hz if s else 0.0,
                         s.rejected + s.device_rejected if s else 0,
                         (s.last_error if s else '') or stats.last_error or self._last_error)
        msg.stop_latched = bool(s and s.latched) or bool(self._carried_latch)
        self.pub_status.publish(msg)

    def _on_diag_timer(self) -> None:
        from batwing_driver.conversions import diagnostics
        sup = self.sup
        stats = self.link.stats() if self.link is not None else LinkStats()
        if sup is None:
            stats.last_error = stats.last_error or self._last_error
        extra = {**(sup.snapshot().diagnostic_values() if sup is not None else {}),
                 # the managed node's state (unconfigured: port closed; inactive: link up,
                 # nothing published, commands refused; active)
                 'lifecycle_state': self.lifecycle_state(),
                 'flap_commands_refused_not_active': self._inactive_commands,
                 # unanswered motor commands dropped for a newer one (never resent)
                 'commands_superseded': stats.commands_superseded,
                 'flap_commands_lost_in_transport': self._gaps.lost,
                 'hardware_free': self._rig is not None,
                 # kernel tty workers at SCHED_FIFO (batwing_common.kworkers; 'off': untouched)
                 'tty_kworkers_fifo': ('off' if self._kworkers is None else
                                       self._kworkers.last.status),
                 # the cutoff the filter runs at (the one asked for until the first sample)
                 'lowpass_cutoff_hz': (self._filter_cutoff if self._filter is not None
                                       else self.cfg.lowpass_cutoff_hz),
                 'max_duty': sup.max_duty if sup is not None else self.cfg.max_duty,
                 'max_frequency_hz': (sup.limits.max_frequency_hz if sup is not None
                                      else self.cfg.limits.max_frequency_hz),
                 **self._rig_wing_events()}
        arr = diagnostics(stats, self._now_s(), 'batwing_driver: rig link', self.port, extra)
        if self.worker_error:      # the reader thread or the hardware-free rig died
            arr.status[0].level, arr.status[0].message = b'\x02', self.worker_error
        self.pub_diag.publish(arr)
        self._check_rig()

    # ---------------------------------------------------------------- failures, the rig
    def _on_reader_died(self, why: str) -> None:
        """The serial reader thread ended unexpectedly (link.py): the node fails."""
        if not self._closed:
            worker_died(self, why, self._on_diag_timer)

    def _check_rig(self) -> None:
        """A hardware-free rig that exited (killed, crashed) is not restarted (DRIVER.md):
        the node fails, ERROR on /diagnostics naming its exit status, exit 3."""
        if self._rig is None or self._closed or self.worker_error or self._rig.alive():
            return
        code = self._rig.proc.returncode
        worker_died(self, f'the hardware-free rig exited with {code}'
                    + (f' (killed by {_signal_name(-code)})' if code < 0 else '')
                    + ': not restarted (a rig that dies is a fault to see, DRIVER.md); '
                    'driver_node stops', self._on_diag_timer)

    def _rig_wing_events(self) -> dict[str, int]:
        """The hardware-free rig's own wing: its plant's numerical resets and domain exits
        (the control socket's ``state``), as /diagnostics ``wing_resets`` and
        ``wing_domain_exits`` (batwing-fit reads them from a bag); {} with a board. Before
        the rig is started (unconfigured) and after it died, the counts it last had (0: none
        yet)."""
        if self.cfg.port:
            return {}
        if self._rig is not None and self._rig.alive():
            from batwing_driver.rig_process import RigControl, RigControlError
            try:
                state = RigControl(self._rig.control_path, timeout_s=0.5).state()
            except RigControlError:
                state = {}      # busy or going: the last counts stand
            for key in ('wing_resets', 'wing_domain_exits'):
                if isinstance(state.get(key), int):
                    self._wing_events[key] = state[key]
        return {'wing_resets': self._wing_events.get('wing_resets', 0),
                'wing_domain_exits': self._wing_events.get('wing_domain_exits', 0)}

    # ---------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop the motors, the reader thread and the hardware-free rig."""
        if self._closed:
            return
        self._closed = True
        self._active = False
        if hasattr(self, 'cfg'):
            self._close_link()


def _signal_name(signum: int) -> str:
    import signal
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f'signal {signum}'


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: DriverNode(), args)


if __name__ == '__main__':
    sys.exit(main())
