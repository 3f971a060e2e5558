"""Link values <-> batwing messages (the only module besides node.py that imports messages)."""

from __future__ import annotations

import math

from batwing_common import currents_cdr
from batwing_common.stamps import split_s
from batwing_msgs.msg import FlapCommand, MotorCurrents, RigStatus
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.serialization import serialize_message

from batwing_driver.commands import CommandRequest
from batwing_driver.link import LinkState, LinkStats, TimedSample

_LEVEL = {LinkState.UP: DiagnosticStatus.OK, LinkState.CONNECTING: DiagnosticStatus.WARN,
          LinkState.TIMEOUT: DiagnosticStatus.ERROR, LinkState.DOWN: DiagnosticStatus.ERROR}


def stamp(t_s: float) -> Time:
    """builtin_interfaces/Time of a host time in seconds (driver_node: its ROS clock;
    batwing_common.stamps.split_s)."""
    sec, nsec = split_s(t_s)
    return Time(sec=sec, nanosec=nsec)


class RigCurrents:
    """/batwing/motor_currents of the rig's samples as CDR bytes, for ``publish(bytes)``: one
    serialised MotorCurrents (source "rig", frame_id empty: currents are not spatial) whose
    fields are rewritten per sample (batwing_common.currents_cdr), instead of a message that
    rclpy converts at each publish (~10 µs of the reader thread per sample, with the GIL)."""

    def __init__(self) -> None:
        m = MotorCurrents()
        m.source = MotorCurrents.SOURCE_RIG
        self._t = currents_cdr.Template(serialize_message(m))

    def fill(self, ts: TimedSample, up_a: float, down_a: float, up_filtered_a: float,
             down_filtered_a: float, cutoff_hz: float, order: int) -> bytes:
        """The sample's message: stamped at its host time, calibrated and filtered currents."""
        t = ts.host_time_s
        sec = math.floor(t)
        s = ts.sample
        self._t.set_stamp(int(sec), min(int((t - sec) * 1e9), 999_999_999))
        self._t.set_fixed((s.seq, ts.device_time_s, up_a, down_a, up_filtered_a,
                           down_filtered_a, cutoff_hz, order, float(s.duty),
                           math.nan if s.phase is None else float(s.phase)))
        return bytes(self._t.buffer)


def command_request(msg: FlapCommand) -> CommandRequest:
    """The domain value of a FlapCommand message."""
    return CommandRequest(enable=bool(msg.enable), frequency_hz=float(msg.frequency_hz),
                          ramp_s=float(msg.ramp_s))


def rig_status(stats: LinkStats, now_s: float, port: str, hardware_free: bool,
               commanded_frequency_hz: float, rejected_commands: int,
               last_error: str) -> RigStatus:
    """RigStatus from the link counters and the driver's own command state."""
    msg = RigStatus()
    msg.header.stamp = stamp(now_s)
    msg.link_state = int(stats.state)
    msg.port = port
    msg.hardware_free = hardware_free
    hello = stats.hello
    if hello is not None:
        msg.firmware_version = hello.firmware_version
        msg.protocol_version = int(hello.protocol_version)
    st = stats.status
    if st is not None and stats.state == LinkState.UP:
        msg.motors_enabled = bool(st.enabled)
        msg.watchdog_tripped = bool(st.watchdog_tripped)
        msg.measured_frequency_hz = float(st.frequency_meas_hz)
        msg.motor_duty = float(st.duty)
    msg.commanded_frequency_hz = float(commanded_frequency_hz)
    msg.sample_rate_hz = float(stats.sample_rate_hz)
    msg.frames_received = int(stats.frames_received)
    msg.crc_errors = int(stats.crc_errors)
    msg.framing_errors = int(stats.framing_errors)
    msg.sequence_gaps = int(stats.sequence_gaps)
    msg.watchdog_trips = int(stats.watchdog_trips)
    msg.rejected_commands = int(rejected_commands)
    msg.reconnects = int(stats.reconnects)
    msg.device_resets = int(stats.device_resets)
    msg.last_error = last_error
    return msg


def diagnostics(stats: LinkStats, now_s: float, name: str, port: str,
                extra: dict[str, object]) -> DiagnosticArray:
    """One DiagnosticStatus for the rig link with every counter as a key/value."""
    arr = DiagnosticArray()
    arr.header.stamp = stamp(now_s)
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = port
    status.level = _LEVEL[stats.state]
    if stats.state == LinkState.UP and stats.status is not None and \
            stats.status.watchdog_tripped:
        status.level = DiagnosticStatus.WARN
    status.message = f'link {stats.state.name}' + (
        f': {stats.last_error}' if stats.state != LinkState.UP and stats.last_error else '')
    values: dict[str, object] = {
        'link_state': stats.state.name, 'frames_received': stats.frames_received,
        'samples_received': stats.samples_received, 'sample_rate_hz': stats.sample_rate_hz,
        'crc_errors': stats.crc_errors, 'framing_errors': stats.framing_errors,
        'bytes_discarded': stats.bytes_discarded, 'sequence_gaps': stats.sequence_gaps,
        'duplicate_samples': stats.duplicate_samples, 'acks': stats.acks,
        'nacks': stats.nacks, 'reconnects': stats.reconnects,
        'device_resets': stats.device_resets, 'timeouts': stats.timeouts,
        'disconnects': stats.disconnects, 'write_errors': stats.write_errors,
        'faults': stats.faults,
        'commands_retried': stats.commands_retried, 'commands_lost': stats.commands_lost,
        'watchdog_trips': stats.watchdog_trips, 'clock_offset_s': stats.clock_offset_s,
        'clock_drift_ppm': stats.clock_drift * 1e6,
        'clock_resets': stats.clock_resets, 'clock_continued': stats.clock_continued,
        'firmware_version': stats.hello.firmware_version if stats.hello else '',
        'last_error': stats.last_error,
    }
    values.update(extra)
    status.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    arr.status = [status]
    return arr


def _text(value: object) -> str:
    if isinstance(value, float):
        return f'{value:.9g}'
    return str(value)
