"""driver_node: the rig's serial link on the ROS graph.

Wires :class:`batwing_driver.link.SerialLink` (its own reader thread) to the topics:

- publishes ``/batwing/motor_currents`` (batwing_msgs/MotorCurrents, one per device sample,
  from the reader thread: calibrated currents, the Butterworth low-pass designed by
  batwing_analysis.filters stepped per sample, stamps from the device clock mapping),
  ``/batwing/rig_status`` (batwing_msgs/RigStatus, ``status_rate_hz``) and ``/diagnostics``;
- subscribes ``/batwing/flap_command``: a command that is NaN, infinite, negative, over a limit
  or arrives while the link is not up is rejected (never forwarded, counted, one log line,
  ``RigStatus.rejected_commands`` and ``last_error``); a command the device NACKs is counted
  and logged the same way, and the driver then counts the motors disarmed (NOT_ENABLED: they
  were off; any other code: the firmware stopped them) until a flap command with enable=true;
- serves ``/batwing/stop`` (std_srvs/Trigger): SetEnable(false) at once.

``port`` empty starts the hardware-free rig (``batwing-fake-rig``) as a child process and uses
its pseudo-terminal. ``close()`` stops the motors, the reader thread and the child.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import math
import os
import shlex
import sys
import tempfile
import threading
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile

from batwing_analysis.filters import design_lowpass
from batwing_common.node_main import run_node
from batwing_common.params import ParameterError, ParamSpec, declare_parameters
from batwing_common.qos import COMMANDS, SAMPLES, STATUS
from batwing_driver import protocol as proto
from batwing_driver.commands import (CommandLimits, check_command, command_frames,
                                     describe_frame, nack_report, NackReport, seq_after)
from batwing_driver.link import LinkConfig, LinkState, SerialLink, TimedSample
from batwing_driver.lowpass import SampleLowPass

#: How long a cmd_seq is remembered (NACK de-duplication, naming the refused command): far
#: longer than the link's retries (0.3 s), far shorter than the 16-bit wrap (~1.8 h).
_SEQ_MEMORY_S = 10.0

PARAMS = (
    ParamSpec('port', '', 'serial device of the rig (e.g. /dev/serial/by-id/...); empty: start '
              'the hardware-free rig on a pseudo-terminal and use it', read_only=True),
    ParamSpec('baud', 500000, 'serial baud rate (PROTOCOL.md: 500000)', min=9600, max=4000000),
    ParamSpec('sample_rate_hz', 500, 'sample rate asked of the device [Hz] (the Uno firmware '
              'takes 10..2000)', min=10, max=20000),
    ParamSpec('lowpass_cutoff_hz', 20.0, '-3 dB cutoff of the published filtered current [Hz]',
              min=0.01, max=2500.0),
    ParamSpec('lowpass_order', 4, 'Butterworth order of the low-pass', min=1, max=12),
    ParamSpec('current_offset_counts', 512.0, 'current-sensor ADC reading at 0 A [counts]',
              min=0.0, max=1023.0),
    ParamSpec('current_a_per_count', 5.0 / 1024.0 / 0.185,
              'current-sensor gain [A per ADC count] (ACS712-5A at 5 V: 0.0264)',
              min=-10.0, max=10.0),
    ParamSpec('max_frequency_hz', 5.0, 'flap commands above this frequency are rejected [Hz]',
              min=0.01, max=65.0),
    ParamSpec('max_duty', 0.95, 'motors are stopped if the device reports a larger |duty|',
              min=0.01, max=1.0),
    ParamSpec('max_ramp_rate_hz_per_s', 10.0,
              'flap commands changing frequency faster than this are rejected [Hz/s]',
              min=0.01, max=1000.0),
    ParamSpec('heartbeat_period_s', 0.1, 'heartbeat period (firmware watchdog: 300 ms) [s]',
              min=0.01, max=0.25),
    ParamSpec('silence_timeout_s', 0.5, 'no frame for this long: LINK_TIMEOUT, reconnect [s]',
              min=0.05, max=10.0),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the serial reader thread '
              '(0: normal scheduling; needs CAP_SYS_NICE or an rtprio limit)', min=0, max=99),
    ParamSpec('status_rate_hz', 10.0, 'RigStatus publishing rate [Hz]', min=1.0, max=50.0),
    ParamSpec('samples_qos_depth', 0, 'history depth of /batwing/motor_currents (0: the shared '
              'batwing_common.qos.SAMPLES depth; about rate x 0.5 s rides out subscriber stalls '
              'at high rates)', min=0, max=100000),
    ParamSpec('frame_id', 'rig', 'header.frame_id of MotorCurrents (the source, "rig")'),
    ParamSpec('rig_backend', 'python', 'hardware-free rig used when port is empty: "python" '
              '(the firmware emulation) or "simavr" (the real firmware image in simavr on the '
              'same plant: batwing-fake-rig --firmware-in-the-loop)',
              choices=('python', 'simavr')),
    ParamSpec('fake_rig_args', '', 'extra command-line arguments of the hardware-free rig '
              '(batwing-fake-rig --help), used when port is empty'),
    ParamSpec('plant_set', [''], 'hardware-free rig plant values KEY=VALUE (batwing-fake-rig '
              '--plant-set; PLANT.md; note: node parameters are recorded in bags)'),
)


@dataclass(frozen=True)
class DriverConfig:
    """The node's parameters, checked once."""

    port: str
    baud: int
    sample_rate_hz: int
    lowpass_cutoff_hz: float
    lowpass_order: int
    current_offset_counts: float
    current_a_per_count: float
    limits: CommandLimits
    max_duty: float
    heartbeat_period_s: float
    silence_timeout_s: float
    realtime_priority: int
    samples_qos_depth: int
    status_rate_hz: float
    frame_id: str
    fake_rig_args: tuple[str, ...]
    rig_backend: str = 'python'

    @classmethod
    def from_params(cls, v: dict[str, object]) -> DriverConfig:
        rate = int(v['sample_rate_hz'])  # type: ignore[call-overload]
        cutoff = float(v['lowpass_cutoff_hz'])  # type: ignore[arg-type]
        if cutoff >= 0.5 * rate:
            raise ParameterError('lowpass_cutoff_hz', cutoff,
                                 f'float below the Nyquist frequency {0.5 * rate} Hz of '
                                 f'sample_rate_hz {rate}')
        if float(v['current_a_per_count']) == 0.0:  # type: ignore[arg-type]
            raise ParameterError('current_a_per_count', 0.0, 'non-zero float in [-10, 10]')
        try:
            rig_args = tuple(shlex.split(str(v['fake_rig_args'])))
        except ValueError as exc:
            raise ParameterError('fake_rig_args', v['fake_rig_args'], f'shell words ({exc})'
                                 ) from None
        return cls(
            port=str(v['port']), baud=int(v['baud']),  # type: ignore[call-overload]
            sample_rate_hz=rate, lowpass_cutoff_hz=cutoff,
            lowpass_order=int(v['lowpass_order']),  # type: ignore[call-overload]
            current_offset_counts=float(v['current_offset_counts']),  # type: ignore[arg-type]
            current_a_per_count=float(v['current_a_per_count']),  # type: ignore[arg-type]
            limits=CommandLimits(float(v['max_frequency_hz']),  # type: ignore[arg-type]
                                 float(v['max_ramp_rate_hz_per_s'])),  # type: ignore[arg-type]
            max_duty=float(v['max_duty']),  # type: ignore[arg-type]
            heartbeat_period_s=float(v['heartbeat_period_s']),  # type: ignore[arg-type]
            silence_timeout_s=float(v['silence_timeout_s']),  # type: ignore[arg-type]
            realtime_priority=int(v['realtime_priority']),  # type: ignore[call-overload]
            samples_qos_depth=int(v['samples_qos_depth']),  # type: ignore[call-overload]
            status_rate_hz=float(v['status_rate_hz']),  # type: ignore[arg-type]
            frame_id=str(v['frame_id']), fake_rig_args=rig_args,
            rig_backend=str(v['rig_backend']))


class DriverNode(Node):
    """See the module docstring."""

    def __init__(self, **kwargs: object) -> None:
        super().__init__('driver_node', **kwargs)  # type: ignore[arg-type]
        from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
        from diagnostic_msgs.msg import DiagnosticArray
        from std_srvs.srv import Trigger

        self.cfg = DriverConfig.from_params(declare_parameters(self, PARAMS))
        cfg = self.cfg
        self._MotorCurrents = MotorCurrents
        self._lock = threading.Lock()          # command state (executor vs reader thread)
        self._rejected = 0
        self._last_error = ''
        self._commanded_hz = 0.0
        self._armed = False
        self._armed_at = 0.0
        self._disarm_at: float | None = None
        self._duty_over = 0
        self._duty_stops = 0                   # motors stopped for a device duty > max_duty
        self._device_rejected = 0              # commands the device nacked (each cmd_seq once)
        self._nacked: dict[int, float] = {}    # cmd_seq -> when its first NACK came (dedup)
        self._sent: OrderedDict[int, tuple[proto.Frame, float]] = OrderedDict()
        self._enable_seq: int | None = None    # cmd_seq of the latest SetEnable(true) sent
        self._enable_at = 0.0                  # and when
        self._filter: SampleLowPass | None = None
        self._filter_rate = 0
        self._rig = None
        self._rig_dir: str | None = None
        self._closed = False
        port = cfg.port
        if not port:
            port = self._start_fake_rig()
        self.port = port

        qos = SAMPLES
        if cfg.samples_qos_depth > 0:
            qos = QoSProfile(history=SAMPLES.history, depth=cfg.samples_qos_depth,
                             reliability=SAMPLES.reliability, durability=SAMPLES.durability)
        self.pub_currents = self.create_publisher(MotorCurrents, '/batwing/motor_currents',
                                                  qos)
        self.pub_status = self.create_publisher(RigStatus, '/batwing/rig_status', STATUS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(FlapCommand, '/batwing/flap_command', self._on_command,
                                 COMMANDS)
        self.create_service(Trigger, '/batwing/stop', self._on_stop)
        self.link = SerialLink(
            LinkConfig(port=port, baud=cfg.baud, heartbeat_period_s=cfg.heartbeat_period_s,
                       silence_timeout_s=cfg.silence_timeout_s,
                       sample_rate_hz=cfg.sample_rate_hz,
                       realtime_priority=cfg.realtime_priority),
            on_samples=self._on_samples, on_event=self._on_link_event,
            on_nack=lambda nack, refused: self._on_nack(nack_report(nack, refused)))
        self.create_timer(1.0 / cfg.status_rate_hz, self._on_status_timer)
        self.create_timer(1.0, self._on_diag_timer)
        self.link.start()
        self.get_logger().info(
            f'driver on {port}{" (hardware-free rig)" if self._rig else ""}: '
            f'{cfg.sample_rate_hz} Hz, low-pass {cfg.lowpass_cutoff_hz} Hz order '
            f'{cfg.lowpass_order}, limits {cfg.limits.max_frequency_hz} Hz, '
            f'{cfg.limits.max_ramp_rate_hz_per_s} Hz/s, duty {cfg.max_duty}')

    # ---------------------------------------------------------------- hardware-free rig
    def _start_fake_rig(self) -> str:
        from batwing_driver.rig.control import RigControlError, RigProcess
        cfg = self.cfg
        self._rig_dir = tempfile.mkdtemp(prefix='batwing-rig-')
        args = ['--rate', str(cfg.sample_rate_hz), '--exit-with-parent',
                '--max-rate', str(max(2000, cfg.sample_rate_hz)),
                '--max-duty', str(cfg.max_duty), *cfg.fake_rig_args,
                *(a for e in self.get_parameter('plant_set').value if e
                  for a in ('--plant-set', e))]
        fil = cfg.rig_backend == 'simavr'
        if fil:
            args.insert(0, '--firmware-in-the-loop')
        try:
            # The simavr backend may first build the firmware and the harness (cached).
            self._rig = RigProcess(args, directory=self._rig_dir, timeout_s=120.0 if fil else
                                   10.0,
                                   executable=[sys.executable, '-m',
                                               'batwing_driver.rig.server'])
        except RigControlError as exc:
            try:
                os.rmdir(self._rig_dir)
            except OSError:
                pass
            raise ParameterError('fake_rig_args', ' '.join(cfg.fake_rig_args),
                                 f'arguments batwing-fake-rig accepts ({exc})') from None
        return self._rig.port

    # ---------------------------------------------------------------- reader thread
    def _design_filters(self, rate_hz: int) -> None:
        cfg = self.cfg
        cutoff = min(cfg.lowpass_cutoff_hz, 0.45 * rate_hz)
        design = design_lowpass(cutoff, float(rate_hz), cfg.lowpass_order)
        # batwing_analysis's design, stepped per sample (== its StreamingLowPass, tested).
        self._filter = SampleLowPass(design, channels=2)
        self._filter_rate = rate_hz
        self._filter_cutoff = cutoff

    def _on_samples(self, samples: list[TimedSample]) -> None:
        """Calibrate, filter and publish a read's samples (runs in the link's thread)."""
        if self._closed or not self.context.ok():
            return                        # shutting down: rclpy can no longer publish
        cfg = self.cfg
        hello = self.link.hello()
        rate = hello.sample_rate_hz if hello is not None else cfg.sample_rate_hz
        if self._filter is None or rate != self._filter_rate:
            self._design_filters(rate)
        lowpass = self._filter.step  # type: ignore[union-attr]
        off, gain = cfg.current_offset_counts, cfg.current_a_per_count
        msg = self._MotorCurrents()
        msg.header.frame_id = cfg.frame_id
        msg.filter_cutoff_hz = float(self._filter_cutoff)
        msg.filter_order = cfg.lowpass_order
        publish = self.pub_currents.publish
        stamp = msg.header.stamp
        for ts in samples:
            s = ts.sample
            up = (s.adc_up - off) * gain
            down = (s.adc_down - off) * gain
            fup, fdown = lowpass((up, down))
            t = ts.host_time_s
            sec = math.floor(t)
            stamp.sec = int(sec)
            stamp.nanosec = min(int((t - sec) * 1e9), 999_999_999)
            msg.seq = s.seq
            msg.device_time_s = ts.device_time_s
            msg.upstroke_raw_a = up
            msg.downstroke_raw_a = down
            msg.upstroke_filtered_a = fup
            msg.downstroke_filtered_a = fdown
            msg.motor_duty = float(s.duty)
            msg.flap_phase_rad = math.nan if s.phase is None else float(s.phase)
            try:
                publish(msg)
            except Exception:  # noqa: BLE001 - rclpy raises RCLError once shut down
                if self.context.ok():
                    raise
                return

    def _on_link_event(self, kind: str, message: str) -> None:
        log = self.get_logger()
        if kind == 'nack':
            return      # reported by _on_nack (on_nack), with the command named
        if kind in ('error', 'fault', 'reset'):
            with self._lock:
                self._last_error = message      # RigStatus.last_error: the latest fault
        if kind in ('connected', 'reset'):
            with self._lock:
                self._armed = False       # motors off until a new command
                self._commanded_hz = 0.0
                self._disarm_at = None
            if kind == 'connected':
                log.info(message)
            else:
                log.warning(message)
        elif kind == 'state':
            if 'UP' in message.split('->')[-1] or 'CONNECTING' in message:
                log.info(message)
            else:
                log.warning(message)
            if self.link.state != LinkState.UP:
                with self._lock:
                    self._armed = False
                    self._commanded_hz = 0.0
                    self._disarm_at = None
        elif kind == 'fault':
            log.error(message)
        elif kind == 'info':
            log.info(message)
        else:
            log.warning(message, throttle_duration_sec=1.0)

    def _on_nack(self, rep: NackReport) -> None:
        """A command the device refused (reader thread): counted, one line, motors disarmed.

        Every NACK leaves the motors off: NOT_ENABLED (SetFrequency/SetDuty while disarmed:
        a watchdog trip, a board reset or a lost SetEnable the driver did not see yet) changes
        nothing on the device, any other code makes the firmware stop them (PROTOCOL.md). So
        the driver's view becomes "disarmed, 0 Hz" at once, and the next flap command with
        enable=true sends SetEnable(true) first; the refused command is never resent. Only a
        SetEnable(true) sent after the refused command (the device may be armed by it) keeps
        the present view.
        """
        now = time.monotonic()
        with self._lock:
            for seq in [q for q, t in self._nacked.items() if now - t > _SEQ_MEMORY_S]:
                del self._nacked[seq]
            if rep.cmd_seq in self._nacked:
                return      # a resent copy of a command already refused: counted once
            self._nacked[rep.cmd_seq] = now
            self._device_rejected += 1
            count = self._rejected + self._device_rejected
            sent = self._sent.get(rep.cmd_seq)
            what = (describe_frame(sent[0]) if sent is not None and
                    now - sent[1] <= _SEQ_MEMORY_S else rep.command)
            line = f'device refused {what} (command #{rep.cmd_seq}): {rep.error}'
            # (An enable older than _SEQ_MEMORY_S cannot be newer than a command whose
            # reply comes now, and the 16-bit comparison is only good for ~30 min.)
            rearmed = (self._enable_seq is not None and
                       now - self._enable_at <= _SEQ_MEMORY_S and
                       seq_after(self._enable_seq, rep.cmd_seq))
            if rearmed:
                line += f' (SetEnable(true) #{self._enable_seq}, sent after it, re-arms them)'
            else:
                self._armed = False
                self._commanded_hz = 0.0
                self._disarm_at = None
                line += (', the motors were not armed (watchdog trip, board reset or a lost '
                         'SetEnable)' if rep.not_enabled else
                         ', the firmware stopped the motors')
                line += ('; driver now counts them disarmed at 0 Hz: send a flap command '
                         'with enable=true to arm them')
            self._last_error = line
        self.get_logger().warning(f'{line} ({count} commands rejected so far)')

    def _remember_locked(self, frames: tuple[proto.Frame, ...], now: float) -> None:
        """Note the motor commands about to be sent (for the NACK line and its re-arm check)."""
        for f in frames:
            seq = getattr(f, 'cmd_seq', None)
            if seq is None:
                continue
            self._sent.pop(seq, None)
            self._sent[seq] = (f, now)
            if isinstance(f, proto.SetEnable) and f.enable:
                self._enable_seq, self._enable_at = seq, now
        while len(self._sent) > 64:
            self._sent.popitem(last=False)

    # ---------------------------------------------------------------- executor callbacks
    def _reject(self, reason: str) -> None:
        with self._lock:
            self._rejected += 1
            self._last_error = f'flap command rejected: {reason}'
            count = self._rejected
        self.get_logger().warning(f'flap command rejected ({count} so far): {reason}')

    def _on_command(self, msg: object) -> None:
        from batwing_driver.conversions import command_request
        req = command_request(msg)  # type: ignore[arg-type]
        stats = self.link.stats()
        status = stats.status
        now = time.monotonic()
        with self._lock:
            armed, commanded = self._armed, self._commanded_hz
            # Where the new ramp starts: the device's ramped set-point (<= 100 ms old) if armed.
            setpoint = 0.0
            if armed:
                setpoint = status.frequency_setpoint_hz if status is not None else commanded
            reason = check_command(req, self.cfg.limits, setpoint)
            if reason is None and stats.state != LinkState.UP:
                reason = f'link {stats.state.name} on {self.port} (commands need LINK_UP)'
            if reason is None:
                plan = command_frames(req, armed, self.link.next_cmd_seq)
                before = (self._armed, self._armed_at, self._commanded_hz, self._disarm_at,
                          self._enable_seq, self._enable_at)
                # The new state is in place before the write: the device's NACK may be read
                # (and disarm the driver, _on_nack) before send() returns.
                self._remember_locked(plan.frames, now)
                self._armed = req.enable or plan.disarm_after_s is not None
                if req.enable and not armed:
                    self._armed_at = now
                self._commanded_hz = plan.target_hz
                self._disarm_at = (now + plan.disarm_after_s
                                   if plan.disarm_after_s is not None else None)
        if reason is not None:
            self._reject(reason)
            return
        ok = all(self.link.send(f) for f in plan.frames)
        if not ok:
            with self._lock:
                (self._armed, self._armed_at, self._commanded_hz, self._disarm_at,
                 self._enable_seq, self._enable_at) = before
            self._reject(f'write to {self.port} failed')
            return
        self.get_logger().info(
            f'flap command: enable={req.enable} frequency {req.frequency_hz} Hz '
            f'ramp {req.ramp_s} s -> {", ".join(type(f).__name__ for f in plan.frames)}')

    def _stop_motors(self, why: str) -> bool:
        sent = self.link.send(proto.SetEnable(cmd_seq=self.link.next_cmd_seq(), enable=False))
        with self._lock:
            self._armed = False
            self._commanded_hz = 0.0
            self._disarm_at = None
        self.get_logger().warning(f'motors stopped: {why}' + ('' if sent else
                                  ' (link down: the device watchdog stops them)'))
        return sent

    def _on_stop(self, request: object, response: object) -> object:
        sent = self._stop_motors('/batwing/stop called')
        response.success = sent  # type: ignore[attr-defined]
        response.message = ('SetEnable(false) sent to ' + self.port if sent else  # type: ignore
                            f'link {self.link.state.name}: nothing sent; the device watchdog '
                            'stops the motors without heartbeats')
        return response

    def _on_status_timer(self) -> None:
        from batwing_driver.conversions import rig_status
        now_mono = time.monotonic()
        stats = self.link.stats()
        with self._lock:
            disarm = self._disarm_at is not None and now_mono >= self._disarm_at
            armed_recently = now_mono - self._armed_at < 0.5
        if disarm:
            self.link.send(proto.SetEnable(cmd_seq=self.link.next_cmd_seq(), enable=False))
            with self._lock:
                self._disarm_at = None
                self._armed = False
        st = stats.status
        if st is not None and stats.state == LinkState.UP:
            if not st.enabled and not armed_recently:
                with self._lock:
                    if self._armed and self._disarm_at is None:
                        self._armed = False          # watchdog trip or a nack stopped them
                        self._commanded_hz = 0.0
            if abs(st.duty) > self.cfg.max_duty + 1e-3:
                self._duty_over += 1
                if self._duty_over == 2:
                    with self._lock:
                        self._duty_stops += 1
                        self._last_error = (f'device duty {st.duty} above max_duty '
                                            f'{self.cfg.max_duty}: motors stopped')
                    self._stop_motors(f'duty {st.duty} above max_duty {self.cfg.max_duty}')
            else:
                self._duty_over = 0
        with self._lock:
            commanded = self._commanded_hz
            rejected = self._rejected + self._device_rejected
            last_error = self._last_error or stats.last_error
        self.pub_status.publish(rig_status(stats, time.time(), self.port, self._rig is not None,
                                           commanded, rejected, last_error))

    def _on_diag_timer(self) -> None:
        from batwing_driver.conversions import diagnostics
        stats = self.link.stats()
        with self._lock:
            extra = {'rejected_commands': self._rejected,
                     'commands_nacked': self._device_rejected,
                     # unanswered motor commands dropped for a newer one (never resent)
                     'commands_superseded': stats.commands_superseded,
                     'duty_limit_stops': self._duty_stops,
                     'commanded_frequency_hz': self._commanded_hz,
                     'hardware_free': self._rig is not None}
        self.pub_diag.publish(diagnostics(stats, time.time(), 'batwing_driver: rig link',
                                          self.port, extra))
        if self._rig is not None and not self._rig.alive():
            self.get_logger().error(f'the hardware-free rig exited with '
                                    f'{self._rig.proc.returncode}', throttle_duration_sec=10.0)

    # ---------------------------------------------------------------- shutdown
    def close(self) -> None:
        """Stop the motors, the reader thread and the hardware-free rig."""
        if self._closed:
            return
        self._closed = True
        link = getattr(self, 'link', None)
        if link is not None:
            link.close(stop_motors=True)
        if self._rig is not None:
            self._rig.stop(timeout_s=1.0)
        if self._rig_dir is not None:
            try:
                os.rmdir(self._rig_dir)
            except OSError:
                pass


def main(args: list[str] | None = None) -> int:
    return run_node(lambda: DriverNode(), args)


if __name__ == '__main__':
    sys.exit(main())
