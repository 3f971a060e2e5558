"""The batwing rig's binary serial protocol: frames, COBS framing, CRC-16, encode and decode.

Pure Python (no ROS, no pyserial): bytes in, frames out. The wire format is specified in
``src/batwing_driver/PROTOCOL.md``; the firmware's C++ codec
(``firmware/batwing_fw/bw_protocol.*``) matches it byte for byte, checked by both test suites
against the shared vectors in ``test/vectors/frames.json``.

A frame on the wire is ``COBS(version, type, payload..., crc16_le) + b"\\x00"``: the CRC is
CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor) over version, type
and payload, sent little-endian like every multi-byte field.

:func:`encode` turns a frame object into wire bytes (raising :class:`ProtocolError`, naming the
field and the value, for anything out of range); :class:`Decoder` is an incremental stream
decoder that never raises on line noise: it counts what it drops and resynchronises on the next
0x00 delimiter.
"""

from __future__ import annotations

import binascii
import enum
import math
import struct
from dataclasses import dataclass
from typing import ClassVar, Union

__all__ = [
    'PROTOCOL_VERSION', 'MAX_RAW_FRAME', 'MAX_ENCODED_FRAME', 'FIRMWARE_VERSION_LEN',
    'PHASE_NONE', 'CMD_SEQ_MODULUS', 'ProtocolError', 'DecodeError', 'ErrorCode', 'FrameType',
    'StateBits', 'StatusFlags', 'Hello', 'Sample', 'Status', 'Ack', 'Nack', 'SetFrequency',
    'SetEnable', 'Heartbeat', 'Identify', 'SetDuty', 'SetSampleRate', 'Frame', 'DEVICE_FRAMES',
    'HOST_FRAMES', 'encode', 'encode_raw', 'decode_frame', 'decode_raw', 'Decoder',
    'cobs_encode', 'cobs_decode', 'crc16', 'frame_type', 'wire_size',
]

PROTOCOL_VERSION: int = 1
"""Version byte carried by every frame; a frame with another version is rejected."""

MAX_RAW_FRAME = 64
"""Largest unstuffed frame (version + type + payload + CRC) either side accepts [bytes]."""
MAX_ENCODED_FRAME = MAX_RAW_FRAME + 1
"""Largest COBS-encoded frame without its delimiter (one code byte per 254 data bytes)."""
FIRMWARE_VERSION_LEN = 16
"""Bytes of the NUL-padded ASCII firmware version string in a Hello frame."""
PHASE_NONE = 0xFFFF
"""Wire value of Sample.phase when the crank phase is not sensed."""
CMD_SEQ_MODULUS = 1 << 16
"""Command sequence numbers (cmd_seq, uint16 on the wire) wrap here."""
_PHASE_SCALE = 65535.0 / (2.0 * math.pi)  # wire counts per radian (65535 counts = 2*pi)
_TWO_PI = 2.0 * math.pi
_CRC_INIT = 0xFFFF


class ProtocolError(ValueError):
    """A frame that cannot be encoded: a field out of range. The message names field and value."""


class DecodeError(ProtocolError):
    """One frame that cannot be decoded. ``reason`` is one of :data:`DecodeError.REASONS`.

    ``raw``: the unstuffed frame when :meth:`Decoder.feed` reports it (``with_errors``) and its
    COBS decoded (``b''`` otherwise), so that a device can NACK it with its cmd_seq and type.
    """

    REASONS: ClassVar[tuple[str, ...]] = (
        'oversize', 'cobs', 'truncated', 'crc', 'version', 'type', 'length', 'field')

    def __init__(self, reason: str, message: str, raw: bytes = b'') -> None:
        super().__init__(f'{reason}: {message}')
        self.reason = reason
        self.raw = raw


class ErrorCode(enum.IntEnum):
    """NACK error codes (Nack.error), sent by the device for a command it refuses."""

    BAD_CRC = 1        # reserved: firmware 1.x never sends it (bad-CRC frames count rx_errors)
    UNKNOWN_TYPE = 2   # valid CRC and version, unknown or device-to-host frame type
    BAD_LENGTH = 3     # payload length does not match the frame type
    OUT_OF_RANGE = 4   # a field outside its allowed range (frequency, duty, rate, bool byte)
    NOT_ENABLED = 5    # SetFrequency / SetDuty while the motors are disabled
    BUSY = 6           # reserved: the device cannot take the command now
    BAD_VERSION = 7    # valid CRC but a protocol version byte the device does not speak


class FrameType(enum.IntEnum):
    """Frame type byte. Host-to-device types are 0x01-0x7F, device-to-host 0x81-0xFF."""

    SET_FREQUENCY = 0x01
    SET_ENABLE = 0x02
    HEARTBEAT = 0x03
    IDENTIFY = 0x04
    SET_DUTY = 0x05
    SET_SAMPLE_RATE = 0x06
    HELLO = 0x81
    SAMPLE = 0x82
    STATUS = 0x83
    ACK = 0x84
    NACK = 0x85


class StateBits(enum.IntFlag):
    """Status frame 'state' byte (decoded into Status.enabled / Status.watchdog_tripped)."""

    ENABLED = 0x01
    WATCHDOG_TRIPPED = 0x02


class StatusFlags(enum.IntFlag):
    """Status.flags bits (uint16)."""

    CRANK_SENSED = 0x0001     # crank sensor pulses arriving: frequency_meas_hz and phase valid
    CLOSED_LOOP = 0x0002      # the speed loop is closing on the crank frequency
    DUTY_MODE = 0x0004        # open-loop duty set by SetDuty (no frequency command)
    RAMPING = 0x0008          # the frequency set-point is still ramping to the command
    SAMPLE_OVERRUN = 0x0010   # a sample was dropped since the last status (TX too slow)
    INVALID_COMMAND = 0x0020  # the motors were stopped by an invalid command (until re-enabled)


# --------------------------------------------------------------------------------------------
# Field checks and conversions (wire <-> SI)


def _int_field(frame: str, name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ProtocolError(f'{frame}.{name}={value!r} is not an integer')
    if not lo <= value <= hi:
        raise ProtocolError(f'{frame}.{name}={value!r} out of range [{lo}, {hi}]')
    return value


def _scaled(frame: str, name: str, value: object, scale: float, lo: int, hi: int,
            unit: str) -> int:
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ProtocolError(f'{frame}.{name}={value!r} is not a number') from None
    if not math.isfinite(x):
        raise ProtocolError(f'{frame}.{name}={value!r} is not finite')
    n = round(x * scale)
    if not lo <= n <= hi:
        raise ProtocolError(
            f'{frame}.{name}={value!r} out of range [{lo / scale:g}, {hi / scale:g}] {unit}')
    return n


def _duty_wire(frame: str, value: object) -> int:
    return _scaled(frame, 'duty', value, 1000.0, -1000, 1000, '(fraction)')


def _freq_wire(frame: str, name: str, value: object) -> int:
    return _scaled(frame, name, value, 1000.0, 0, 0xFFFF, 'Hz')


def _phase_wire(value: float | None) -> int:
    if value is None:
        return PHASE_NONE
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ProtocolError(f'Sample.phase={value!r} is not a number or None') from None
    if not (math.isfinite(x) and 0.0 <= x < _TWO_PI):
        raise ProtocolError(f'Sample.phase={value!r} out of range [0, 2*pi) rad (or None)')
    n = round(x * _PHASE_SCALE)
    return 0 if n >= PHASE_NONE else n  # just below 2*pi rounds onto 2*pi == 0


def _phase_si(n: int) -> float | None:
    return None if n == PHASE_NONE else n / _PHASE_SCALE


# --------------------------------------------------------------------------------------------
# Frames. Each class knows its type byte, its payload struct and how to pack/unpack it.


@dataclass(frozen=True, slots=True)
class Hello:
    """Device -> host, at boot and in answer to Identify."""

    firmware_version: str     # ASCII, at most FIRMWARE_VERSION_LEN bytes
    protocol_version: int     # protocol version the firmware speaks
    sample_rate_hz: int       # sample frames per second the device sends when running
    device_time_us: int       # device clock [us since reset], uint32, wraps every 71.6 min

    TYPE: ClassVar[int] = FrameType.HELLO
    STRUCT: ClassVar[struct.Struct] = struct.Struct(f'<IHB{FIRMWARE_VERSION_LEN}s')

    def _pack(self) -> bytes:
        n = 'Hello'
        try:
            fw = self.firmware_version.encode('ascii')
        except (AttributeError, UnicodeEncodeError):
            raise ProtocolError(
                f'{n}.firmware_version={self.firmware_version!r} is not an ASCII string'
            ) from None
        if len(fw) > FIRMWARE_VERSION_LEN or b'\x00' in fw:
            raise ProtocolError(f'{n}.firmware_version={self.firmware_version!r} longer than '
                                f'{FIRMWARE_VERSION_LEN} bytes or contains NUL')
        return self.STRUCT.pack(
            _int_field(n, 'device_time_us', self.device_time_us, 0, 0xFFFFFFFF),
            _int_field(n, 'sample_rate_hz', self.sample_rate_hz, 1, 0xFFFF),
            _int_field(n, 'protocol_version', self.protocol_version, 0, 0xFF), fw)

    @classmethod
    def _unpack(cls, raw: bytes) -> Hello:
        t, rate, ver, fw = cls.STRUCT.unpack_from(raw, 2)
        try:
            text = fw.rstrip(b'\x00').decode('ascii')
        except UnicodeDecodeError:
            raise DecodeError('field', f'Hello.firmware_version {fw!r} is not ASCII') from None
        if b'\x00' in fw.rstrip(b'\x00'):
            raise DecodeError('field', f'Hello.firmware_version {fw!r} has NUL inside')
        return cls(text, ver, rate, t)


@dataclass(frozen=True, slots=True)
class Sample:
    """Device -> host, one per sample period: both motor-current ADC readings."""

    seq: int                  # sample sequence number, uint32, +1 per sample period (gaps = drops)
    device_time_us: int       # device clock at the conversion [us], uint32
    adc_up: int               # upstroke motor current sensor, raw 10-bit ADC counts 0..1023
    adc_down: int             # downstroke motor current sensor, raw counts 0..1023
    duty: float               # PWM duty applied to both motors [-1, 1] (wire: int16 per-mille)
    phase: float | None       # crank angle [rad] in [0, 2*pi), None if not sensed (wire: uint16)

    TYPE: ClassVar[int] = FrameType.SAMPLE
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<IIHHhH')

    def _pack(self) -> bytes:
        n = 'Sample'
        return self.STRUCT.pack(
            _int_field(n, 'seq', self.seq, 0, 0xFFFFFFFF),
            _int_field(n, 'device_time_us', self.device_time_us, 0, 0xFFFFFFFF),
            _int_field(n, 'adc_up', self.adc_up, 0, 1023),
            _int_field(n, 'adc_down', self.adc_down, 0, 1023),
            _duty_wire(n, self.duty), _phase_wire(self.phase))

    @classmethod
    def _unpack(cls, raw: bytes) -> Sample:
        seq, t, up, down, duty, ph = cls.STRUCT.unpack_from(raw, 2)
        if up > 1023 or down > 1023 or not -1000 <= duty <= 1000:
            raise DecodeError('field', f'Sample adc_up={up} adc_down={down} duty={duty}/1000')
        return cls(seq, t, up, down, duty / 1000.0,
                   None if ph == PHASE_NONE else ph / _PHASE_SCALE)


@dataclass(frozen=True, slots=True)
class Status:
    """Device -> host, about 10 Hz and at once on a state change (enable, watchdog trip)."""

    device_time_us: int       # device clock [us], uint32
    enabled: bool             # motors enabled (SetEnable(true) and not stopped since)
    frequency_cmd_hz: float   # commanded (target) flapping frequency [Hz] (wire: uint16 mHz)
    frequency_meas_hz: float  # crank frequency measured by the sensor [Hz], 0 if not sensed
    duty: float               # PWM duty applied to both motors [-1, 1]
    watchdog_tripped: bool    # motors stopped for missing heartbeats; cleared by SetEnable(true)
    watchdog_trips: int       # watchdog trips since reset, uint16 (saturates)
    rx_errors: int            # received frames dropped (COBS, CRC, oversize), uint32
    flags: int                # StatusFlags bits, uint16
    frequency_setpoint_hz: float = 0.0  # ramped set-point the speed loop follows now [Hz]

    TYPE: ClassVar[int] = FrameType.STATUS
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<IBHHHHhHI')

    def _pack(self) -> bytes:
        n = 'Status'
        state = (StateBits.ENABLED if self.enabled else 0) | (
            StateBits.WATCHDOG_TRIPPED if self.watchdog_tripped else 0)
        return self.STRUCT.pack(
            _int_field(n, 'device_time_us', self.device_time_us, 0, 0xFFFFFFFF), int(state),
            _int_field(n, 'flags', self.flags, 0, 0xFFFF),
            _freq_wire(n, 'frequency_cmd_hz', self.frequency_cmd_hz),
            _freq_wire(n, 'frequency_meas_hz', self.frequency_meas_hz),
            _freq_wire(n, 'frequency_setpoint_hz', self.frequency_setpoint_hz),
            _duty_wire(n, self.duty),
            _int_field(n, 'watchdog_trips', self.watchdog_trips, 0, 0xFFFF),
            _int_field(n, 'rx_errors', self.rx_errors, 0, 0xFFFFFFFF))

    @classmethod
    def _unpack(cls, raw: bytes) -> Status:
        t, state, flags, fcmd, fmeas, fset, duty, trips, rx = cls.STRUCT.unpack_from(raw, 2)
        if state & ~0x03 or not -1000 <= duty <= 1000:
            raise DecodeError('field', f'Status state=0x{state:02x} duty={duty}/1000')
        return cls(t, bool(state & 1), fcmd / 1000.0, fmeas / 1000.0, duty / 1000.0,
                   bool(state & 2), trips, rx, flags, fset / 1000.0)


@dataclass(frozen=True, slots=True)
class Ack:
    """Device -> host: the command cmd_seq of type cmd_type was accepted."""

    cmd_seq: int              # the command's cmd_seq, uint16
    cmd_type: int             # the command's frame type byte (FrameType), uint8

    TYPE: ClassVar[int] = FrameType.ACK
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<HB')

    def _pack(self) -> bytes:
        return self.STRUCT.pack(_int_field('Ack', 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                _int_field('Ack', 'cmd_type', int(self.cmd_type), 0, 0xFF))

    @classmethod
    def _unpack(cls, raw: bytes) -> Ack:
        return cls(*cls.STRUCT.unpack_from(raw, 2))


@dataclass(frozen=True, slots=True)
class Nack:
    """Device -> host: the command was refused (and the motors stopped, see PROTOCOL.md)."""

    cmd_seq: int              # the command's cmd_seq (0 if it could not be read), uint16
    cmd_type: int             # the command's frame type byte, uint8
    error: ErrorCode          # why

    TYPE: ClassVar[int] = FrameType.NACK
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<HBB')

    def _pack(self) -> bytes:
        try:
            err = ErrorCode(self.error)
        except ValueError:
            raise ProtocolError(f'Nack.error={self.error!r} is not an ErrorCode') from None
        return self.STRUCT.pack(_int_field('Nack', 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                _int_field('Nack', 'cmd_type', int(self.cmd_type), 0, 0xFF),
                                int(err))

    @classmethod
    def _unpack(cls, raw: bytes) -> Nack:
        seq, typ, err = cls.STRUCT.unpack_from(raw, 2)
        try:
            code = ErrorCode(err)
        except ValueError:
            raise DecodeError('field', f'Nack.error={err} is not an ErrorCode') from None
        return cls(seq, typ, code)


@dataclass(frozen=True, slots=True)
class SetFrequency:
    """Host -> device: ramp the flapping frequency linearly to frequency_hz over ramp_s."""

    cmd_seq: int              # uint16, echoed in the Ack/Nack
    frequency_hz: float       # target [Hz], 0..65.535 on the wire (uint16 mHz)
    ramp_s: float             # ramp duration [s], 0..65.535 (uint16 ms); 0 = step

    TYPE: ClassVar[int] = FrameType.SET_FREQUENCY
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<HHH')

    def _pack(self) -> bytes:
        n = 'SetFrequency'
        return self.STRUCT.pack(_int_field(n, 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                _freq_wire(n, 'frequency_hz', self.frequency_hz),
                                _scaled(n, 'ramp_s', self.ramp_s, 1000.0, 0, 0xFFFF, 's'))

    @classmethod
    def _unpack(cls, raw: bytes) -> SetFrequency:
        seq, mhz, ms = cls.STRUCT.unpack_from(raw, 2)
        return cls(seq, mhz / 1000.0, ms / 1000.0)


@dataclass(frozen=True, slots=True)
class SetEnable:
    """Host -> device: enable (arm) or disable (stop at once) the motors."""

    cmd_seq: int
    enable: bool

    TYPE: ClassVar[int] = FrameType.SET_ENABLE
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<HB')

    def _pack(self) -> bytes:
        return self.STRUCT.pack(_int_field('SetEnable', 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                1 if self.enable else 0)

    @classmethod
    def _unpack(cls, raw: bytes) -> SetEnable:
        seq, en = cls.STRUCT.unpack_from(raw, 2)
        if en > 1:
            raise DecodeError('field', f'SetEnable.enable byte {en} is not 0 or 1')
        return cls(seq, bool(en))


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Host -> device: keeps the watchdog fed (any valid command does)."""

    cmd_seq: int

    TYPE: ClassVar[int] = FrameType.HEARTBEAT
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<H')

    def _pack(self) -> bytes:
        return self.STRUCT.pack(_int_field('Heartbeat', 'cmd_seq', self.cmd_seq, 0, 0xFFFF))

    @classmethod
    def _unpack(cls, raw: bytes) -> Heartbeat:
        return cls(*cls.STRUCT.unpack_from(raw, 2))


@dataclass(frozen=True, slots=True)
class Identify:
    """Host -> device: the device acks, then sends a Hello."""

    cmd_seq: int

    TYPE: ClassVar[int] = FrameType.IDENTIFY
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<H')

    def _pack(self) -> bytes:
        return self.STRUCT.pack(_int_field('Identify', 'cmd_seq', self.cmd_seq, 0, 0xFFFF))

    @classmethod
    def _unpack(cls, raw: bytes) -> Identify:
        return cls(*cls.STRUCT.unpack_from(raw, 2))


@dataclass(frozen=True, slots=True)
class SetDuty:
    """Host -> device: open-loop duty on both motors (leaves frequency mode)."""

    cmd_seq: int
    duty: float               # [-1, 1] (wire: int16 per-mille)

    TYPE: ClassVar[int] = FrameType.SET_DUTY
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<Hh')

    def _pack(self) -> bytes:
        return self.STRUCT.pack(_int_field('SetDuty', 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                _duty_wire('SetDuty', self.duty))

    @classmethod
    def _unpack(cls, raw: bytes) -> SetDuty:
        seq, duty = cls.STRUCT.unpack_from(raw, 2)
        if not -1000 <= duty <= 1000:
            raise DecodeError('field', f'SetDuty.duty={duty}/1000 out of [-1, 1]')
        return cls(seq, duty / 1000.0)


@dataclass(frozen=True, slots=True)
class SetSampleRate:
    """Host -> device: change the sample rate (the device answers with a Hello after the Ack)."""

    cmd_seq: int
    sample_rate_hz: int       # uint16; the firmware accepts 10..its maximum (PROTOCOL.md)

    TYPE: ClassVar[int] = FrameType.SET_SAMPLE_RATE
    STRUCT: ClassVar[struct.Struct] = struct.Struct('<HH')

    def _pack(self) -> bytes:
        n = 'SetSampleRate'
        return self.STRUCT.pack(_int_field(n, 'cmd_seq', self.cmd_seq, 0, 0xFFFF),
                                _int_field(n, 'sample_rate_hz', self.sample_rate_hz, 1, 0xFFFF))

    @classmethod
    def _unpack(cls, raw: bytes) -> SetSampleRate:
        return cls(*cls.STRUCT.unpack_from(raw, 2))


Frame = Union[Hello, Sample, Status, Ack, Nack, SetFrequency, SetEnable, Heartbeat, Identify,
              SetDuty, SetSampleRate]
DEVICE_FRAMES: tuple[type, ...] = (Hello, Sample, Status, Ack, Nack)
HOST_FRAMES: tuple[type, ...] = (SetFrequency, SetEnable, Heartbeat, Identify, SetDuty,
                                 SetSampleRate)
_BY_TYPE: dict[int, type] = {int(c.TYPE): c for c in DEVICE_FRAMES + HOST_FRAMES}
_RAW_LEN: dict[int, int] = {t: c.STRUCT.size + 4 for t, c in _BY_TYPE.items()}


def frame_type(frame: Frame | type) -> FrameType:
    """The type byte of a frame (instance or class), e.g. for Ack.cmd_type."""
    return FrameType(frame.TYPE)


def wire_size(cls: type) -> int:
    """Bytes one frame of this class takes on the wire, delimiter included (COBS adds one)."""
    return cls.STRUCT.size + 4 + 1 + 1  # version, type, crc16; COBS code byte; delimiter


# --------------------------------------------------------------------------------------------
# CRC and COBS


def crc16(data: bytes | bytearray | memoryview, crc: int = _CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); ``crc16(b'123456789') == 0x29B1``."""
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes | bytearray) -> bytes:
    """Consistent Overhead Byte Stuffing: the result has no 0x00 (delimiter not appended)."""
    out = bytearray()
    blocks = bytes(data).split(b'\x00')
    last = len(blocks) - 1
    for i, block in enumerate(blocks):  # every block but the last stood before a 0x00
        while len(block) >= 254:
            out.append(0xFF)
            out += block[:254]
            block = block[254:]
            if not block and i == last:  # a full block ends the data: no trailing 0x01
                return bytes(out)
        out.append(len(block) + 1)
        out += block
    return bytes(out)


def cobs_decode(data: bytes | bytearray | memoryview) -> bytes:
    """Inverse of :func:`cobs_encode`; raises DecodeError('cobs') on a malformed block."""
    out = bytearray()
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise DecodeError('cobs', f'0x00 code byte at offset {i}')
        end = i + code
        if end > n:
            raise DecodeError('cobs', f'code byte {code} at offset {i} runs past the end ({n})')
        out += data[i + 1:end]
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


# --------------------------------------------------------------------------------------------
# Encode / decode


def encode_raw(frame: Frame) -> bytes:
    """The unstuffed frame: version, type, payload, CRC-16 (little-endian)."""
    try:
        pack = frame._pack
    except AttributeError:
        raise ProtocolError(f'{frame!r} is not a protocol frame') from None
    body = bytes((PROTOCOL_VERSION, frame.TYPE)) + pack()
    crc = binascii.crc_hqx(body, _CRC_INIT)
    return body + bytes((crc & 0xFF, crc >> 8))


def encode(frame: Frame) -> bytes:
    """Complete wire bytes of one frame, including the trailing 0x00 delimiter."""
    return cobs_encode(encode_raw(frame)) + b'\x00'


def decode_raw(raw: bytes) -> Frame:
    """Decode one unstuffed frame (version, type, payload, CRC); raises DecodeError."""
    n = len(raw)
    if n > MAX_RAW_FRAME:
        raise DecodeError('oversize', f'{n} bytes > {MAX_RAW_FRAME}')
    if n < 4:
        raise DecodeError('truncated', f'{n} bytes, a frame has at least 4')
    crc = binascii.crc_hqx(raw[:-2], _CRC_INIT)
    got = raw[-2] | (raw[-1] << 8)
    if crc != got:
        raise DecodeError('crc', f'CRC 0x{got:04x} on the wire, 0x{crc:04x} computed')
    if raw[0] != PROTOCOL_VERSION:
        raise DecodeError('version', f'protocol version {raw[0]}, expected {PROTOCOL_VERSION}')
    cls = _BY_TYPE.get(raw[1])
    if cls is None:
        raise DecodeError('type', f'unknown frame type 0x{raw[1]:02x}')
    if n != _RAW_LEN[raw[1]]:
        raise DecodeError('length', f'{cls.__name__} frame of {n} bytes, expected '
                          f'{_RAW_LEN[raw[1]]}')
    return cls._unpack(raw)


def decode_frame(wire: bytes) -> Frame:
    """Decode exactly one COBS frame, with or without its trailing delimiter."""
    if wire.endswith(b'\x00'):
        wire = wire[:-1]
    if b'\x00' in wire:
        raise DecodeError('cobs', '0x00 inside a frame')
    if len(wire) > MAX_ENCODED_FRAME:
        raise DecodeError('oversize', f'{len(wire)} encoded bytes > {MAX_ENCODED_FRAME}')
    return decode_raw(cobs_decode(wire))


class Decoder:
    """Incremental stream decoder: feed it any chunks of bytes, get complete frames back.

    Never raises on bad input: a malformed, truncated, corrupted or oversize frame is dropped,
    counted, and decoding resumes after the next 0x00 delimiter. Empty frames (two delimiters in
    a row) are ignored, not counted. Counters are totals since construction:

    - ``frames_ok``: frames decoded.
    - ``crc_errors``: frames dropped for a bad CRC.
    - ``framing_errors``: every other dropped frame (COBS, truncated, oversize, wrong version,
      unknown type, bad length, bad field); the breakdown is in ``version_errors``,
      ``type_errors``, ``length_errors``, ``oversize_errors``.
    - ``bytes_discarded``: bytes of all dropped frames (delimiters not counted).

    ``last_error`` describes the last dropped frame ("" if none); ``last_bad_version`` is the
    version byte of the last frame dropped for its version (None if none), so a host can say
    which protocol a device speaks.
    """

    __slots__ = ('_buf', '_discarding', 'frames_ok', 'crc_errors', 'framing_errors',
                 'bytes_discarded', 'version_errors', 'type_errors', 'length_errors',
                 'oversize_errors', 'last_error', 'last_bad_version')

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.frames_ok = 0
        self.crc_errors = 0
        self.framing_errors = 0
        self.bytes_discarded = 0
        self.version_errors = 0
        self.type_errors = 0
        self.length_errors = 0
        self.oversize_errors = 0
        self.last_error = ''
        self.last_bad_version: int | None = None

    def reset(self) -> None:
        """Drop a partial frame (e.g. after reopening the port); counters are kept."""
        self._buf.clear()
        self._discarding = False

    @property
    def pending(self) -> int:
        """Bytes of an incomplete frame held in the buffer."""
        return len(self._buf)

    def feed(self, data: bytes | bytearray | memoryview, with_errors: bool = False
             ) -> list[Frame]:
        """Consume bytes; return the frames completed by them (possibly none).

        ``with_errors``: the dropped frames too, as :class:`DecodeError` values (with ``raw``)
        in stream order among the frames (what a device needs to NACK them in order).
        """
        buf = self._buf
        if type(data) is memoryview:
            data = data.tobytes()
        if b'\x00' not in data:
            if self._discarding:
                self.bytes_discarded += len(data)
                return []
            buf += data
            if len(buf) > MAX_ENCODED_FRAME:
                self._oversize(len(buf))
                buf.clear()
                self._discarding = True
                if with_errors:
                    return [DecodeError('oversize', self.last_error)]  # type: ignore[list-item]
            return []
        buf += data
        parts = buf.split(b'\x00')
        self._buf = bytearray(parts.pop())
        out: list[Frame] = []
        if self._discarding:
            self._discarding = False
            self.bytes_discarded += len(parts[0])
            parts[0] = b''
        for chunk in parts:
            if not chunk:
                continue
            if len(chunk) > MAX_ENCODED_FRAME:
                self._oversize(len(chunk))
                if with_errors:
                    out.append(DecodeError('oversize', self.last_error))  # type: ignore[arg-type]
                continue
            raw = b''
            try:
                raw = cobs_decode(chunk)
                frame = decode_raw(raw)
            except DecodeError as e:
                self._count(e, chunk)
                if with_errors:
                    e.raw = raw
                    out.append(e)  # type: ignore[arg-type]
                continue
            self.frames_ok += 1
            out.append(frame)
        if len(self._buf) > MAX_ENCODED_FRAME:
            self._oversize(len(self._buf))
            self._buf.clear()
            self._discarding = True
            if with_errors:
                out.append(DecodeError('oversize', self.last_error))  # type: ignore[arg-type]
        return out

    def _oversize(self, n: int) -> None:
        self.framing_errors += 1
        self.oversize_errors += 1
        self.bytes_discarded += n
        self.last_error = f'oversize: more than {MAX_ENCODED_FRAME} bytes without a delimiter'

    def _count(self, e: DecodeError, chunk: bytes) -> None:
        self.bytes_discarded += len(chunk)
        self.last_error = str(e)
        if e.reason == 'crc':
            self.crc_errors += 1
            return
        self.framing_errors += 1
        if e.reason == 'version':
            self.version_errors += 1
            try:
                self.last_bad_version = cobs_decode(chunk)[0]
            except DecodeError:  # pragma: no cover - decoded once already
                pass
        elif e.reason == 'type':
            self.type_errors += 1
        elif e.reason == 'length':
            self.length_errors += 1
        elif e.reason == 'oversize':
            self.oversize_errors += 1
