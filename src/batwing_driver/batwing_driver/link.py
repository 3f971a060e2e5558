"""The serial link to the rig: open the port, read in its own thread, reconnect (ROS-free).

:class:`SerialLink` owns one serial device (a real board's tty or the hardware-free rig's
pseudo-terminal; opened with pyserial either way). Its reader thread blocks on the port, feeds
the bytes to :class:`batwing_driver.protocol.Decoder`, maps the device clock of each sample to
host time (:class:`batwing_driver.clock.DeviceClock`) and hands the samples to a callback, in
that thread. Other threads send commands with :meth:`SerialLink.send` (serialised by a lock).

Link states (:class:`batwing_common.link_state.LinkState`, the values of
``batwing_msgs/RigStatus.link_state``):

- ``DOWN``: no device (the path is absent or cannot be opened); the path is polled every
  ``reopen_period_s`` so a device that comes back is reopened well within 1 s.
- ``CONNECTING``: the port is open, an Identify is sent every ``identify_period_s`` until the
  device answers with its hello frame.
- ``UP``: hello seen, frames arriving. On each new connection the link first sends
  SetEnable(false): the motors stay off until the host sends a new command. Heartbeats go out
  every ``heartbeat_period_s`` (the firmware's watchdog: ``batwing_common.limits.WATCHDOG_S``).
- ``TIMEOUT``: the device went silent (no frame for ``silence_timeout_s`` while up, or no hello
  for ``boot_s + hello_timeout_s`` after the first Identify of an opening): the port is closed
  and reopened, and the state stays ``TIMEOUT`` until the device talks again.

A board that resets when its port is opened (an Uno: DTR pulses its reset line, the bootloader
runs for up to a second and drops the first bytes, then the sketch says hello) needs
``boot_s``: with only ``hello_timeout_s`` (1 s) the link gave up just before the hello,
reopened the port and so reset the board again, for ever. The Identifies sent meanwhile are
lost in the bootloader, harmless; a board that does not reset answers the first one.

Faults never escape the thread: a vanished device, an I/O error, line noise (skipped and
counted by the decoder, which resynchronises on the next delimiter), a device reset (a hello
while up that the host did not ask for, or a device clock that steps back: counted in
``device_resets``). Sequence numbers are checked within a connection (``sequence_gaps``,
``duplicate_samples``); a reconnect or a reset starts the count afresh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import enum
import os
import select
import threading
import time
import traceback
from typing import Callable

import serial

from batwing_common import limits
from batwing_common.link_state import LinkState
from batwing_common.realtime import enter_realtime
from batwing_driver import protocol as proto
from batwing_driver.clock import DEVICE_US_MODULUS, DeviceClock


class EventKind(enum.Enum):
    """What a :class:`LinkEvent` reports."""

    STATE = 'state'           # the link state changed (``state``: the new one)
    CONNECTED = 'connected'   # hello seen: the link is up on a new connection
    RESET = 'reset'           # the board reset while up (motors off)
    NACK = 'nack'             # the device refused a command (also handed to ``on_nack``)
    ERROR = 'error'           # an I/O error, a timeout, a missing device path, a lost command
    FAULT = 'fault'           # an unexpected exception caught in the reader thread
    INFO = 'info'             # nothing wrong (e.g. the reader's scheduling)


@dataclass(frozen=True)
class LinkEvent:
    """One state change or fault of the link, with a one-line message for the log."""

    kind: EventKind
    message: str
    state: LinkState | None = None       # STATE: the new state
    previous: LinkState | None = None    # STATE: the state before


@dataclass(frozen=True)
class LinkConfig:
    """How to open and watch the port."""

    port: str
    baud: int = limits.BAUD               # the firmware's (a pty ignores it)
    heartbeat_period_s: float = 0.1       # well under the firmware's watchdog (WATCHDOG_S)
    silence_timeout_s: float = 0.5        # no frame for this long while up -> TIMEOUT
    hello_timeout_s: float = 1.0          # no hello this long after Identify -> TIMEOUT
    boot_s: float = 0.0                   # more hello wait after an opening: the board's
                                          # reset on open and bootloader (an Uno: ~0.5-1 s)
    identify_period_s: float = 0.2        # Identify resent while connecting
    reopen_period_s: float = 0.1          # path polled this often while down
    read_timeout_s: float = 0.02          # longest blocking read (timers checked after it)
    seq_modulus: int = 1 << 32            # sample sequence numbers wrap here
    sample_rate_hz: int | None = None     # ask the device for this rate (None: keep its own)
    realtime_priority: int = 0            # > 0: SCHED_FIFO priority of the reader thread
                                          # (batwing_common.realtime.enter_realtime)

    def __post_init__(self) -> None:
        if not self.port:
            raise ValueError('port: a device path is required, got an empty string')
        if not 0.0 <= self.boot_s <= 60.0:
            raise ValueError(f'boot_s must be within 0..60 s, got {self.boot_s!r}')
        for name in ('heartbeat_period_s', 'silence_timeout_s', 'hello_timeout_s',
                     'identify_period_s', 'reopen_period_s', 'read_timeout_s'):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f'{name} must be > 0 s, got {value!r}')
        if self.heartbeat_period_s >= limits.WATCHDOG_S:
            raise ValueError(f'heartbeat_period_s must be < {limits.WATCHDOG_S} s (the firmware '
                             f'watchdog), got {self.heartbeat_period_s!r}')


@dataclass(frozen=True)
class TimedSample:
    """A decoded sample with its device time mapped to host time."""

    sample: proto.Sample
    host_time_s: float      # device clock mapped to the host ``clock`` [s] (node: ROS time)
    device_time_s: float    # unwrapped device clock [s]
    receive_time_s: float   # host time at which its bytes were read


@dataclass
class LinkStats:
    """Counters (totals since the link was created) and the latest device reports."""

    state: LinkState = LinkState.DOWN
    frames_received: int = 0
    crc_errors: int = 0
    framing_errors: int = 0
    bytes_discarded: int = 0
    samples_received: int = 0
    sequence_gaps: int = 0
    duplicate_samples: int = 0
    nacks: int = 0
    acks: int = 0
    unexpected_frames: int = 0
    reconnects: int = 0
    connections: int = 0
    device_resets: int = 0
    timeouts: int = 0
    disconnects: int = 0
    write_errors: int = 0
    faults: int = 0                    # unexpected exceptions caught in the reader thread
    heartbeats_sent: int = 0
    commands_retried: int = 0
    commands_lost: int = 0
    commands_superseded: int = 0       # unanswered motor commands dropped for a newer one
    watchdog_trips: int = 0            # device watchdog trips seen in status frames (total)
    sample_rate_hz: float = 0.0
    hello: proto.Hello | None = None
    status: proto.Status | None = None
    last_error: str = ''
    clock_offset_s: float = float('nan')
    clock_drift: float = 0.0
    clock_resets: int = 0              # the clock mapping started over (DeviceClock.resets)
    clock_continued: int = 0           # reconnections that kept it (the device clock ran on)
    extra: dict[str, float] = field(default_factory=dict)


SampleCallback = Callable[[list[TimedSample]], None]
#: (the device's Nack, the refused command as sent or None if no longer pending)
NackCallback = Callable[[proto.Nack, 'proto.Frame | None'], None]
EventCallback = Callable[[LinkEvent], None]


#: the most one read takes from the port (an Uno at 115200 baud sends ~11.5 kB/s)
READ_MAX = 65536


def read_available(fd: int, timeout_s: float) -> bytes:
    """What the port ``fd`` holds now, or the first bytes that come within ``timeout_s``
    (``b''`` if none): one ``select`` and one ``read`` per wake-up. pyserial's
    ``in_waiting`` + ``read(1)`` + ``read(n)`` took an ioctl, two selects and two reads, and its
    Python around them, per frame (issue #23). A port that is readable but gives no bytes is
    gone (an unplugged board, a pty whose other side closed): SerialException, like pyserial."""
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        return b''
    try:
        data = os.read(fd, READ_MAX)
    except BlockingIOError:      # pyserial opens the port O_NONBLOCK: readable, then taken
        return b''
    if not data:
        raise serial.SerialException('device reports readiness to read but returned no data '
                                     '(device disconnected or multiple access on port?)')
    return data


#: samples handed to ``on_samples`` at a time: between two chunks a due heartbeat goes out
#: (16 samples: 32 ms of a 500 Hz stream; publishing them takes ~1-2 ms on a quiet host)
SAMPLE_CHUNK = 16


class SerialLink:
    """The port, its reader thread and its counters. Call :meth:`start`, then :meth:`close`.

    ``on_samples`` gets each read's samples (in order, at most :data:`SAMPLE_CHUNK` a call) in
    the reader thread; ``on_event`` gets a :class:`LinkEvent` for each state change and fault
    (in the reader thread or, for a failed write, the sender's). A missing device path is
    reported once per outage (an ``ERROR`` naming the path), then polled quietly. ``on_nack``
    gets each device Nack with the refused command frame (None when it was no longer pending),
    in the reader thread, before the ``nack`` event. ``clock`` is the host time source
    (seconds), injectable for tests.
    """

    def __init__(self, config: LinkConfig, on_samples: SampleCallback,
                 on_event: EventCallback | None = None,
                 clock: Callable[[], float] = time.time,
                 on_nack: NackCallback | None = None,
                 on_died: Callable[[str], object] | None = None) -> None:
        self.config = config
        # the reader thread ended other than by close() (an exception its loop could not
        # contain, a BaseException): the cause, one line (driver_node fails, exit 3)
        self._on_died = on_died
        self.died: str = ''
        self._on_samples = on_samples
        self._on_event = on_event or (lambda event: None)
        self._on_nack = on_nack or (lambda nack, refused: None)
        self._now = clock
        self._lock = threading.Lock()        # guards the port for writes, open and close
        self._stats_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: serial.Serial | None = None
        self._decoder = proto.Decoder()
        self._decoder_base = (0, 0, 0, 0)    # counters of decoders already retired
        self._device_clock = DeviceClock()
        self._stats = LinkStats()
        self._cmd_seq = 0
        self._last_seq: int | None = None
        self._ever_up = False
        self._timed_out = False
        self._missing_reported = False
        self._opened_at = 0.0
        self._first_identify_at: float | None = None   # this opening's first Identify
        self._last_frame_at = 0.0
        self._last_identify_at = -1e9
        self._last_heartbeat_at = -1e9
        self._rate_window_start = 0.0
        self._rate_window_count = 0
        self._pending: dict[int, _Pending] = {}
        self._last_trips: int | None = None   # device's saturating counter, this boot

    # ---------------------------------------------------------------- public API
    def start(self) -> None:
        """Start the reader thread (it opens the port when the path exists)."""
        if self._thread is not None:
            raise RuntimeError('link already started')
        self._thread = threading.Thread(target=self._reader, name='batwing-link-reader',
                                        daemon=True)
        self._thread.start()

    def close(self, stop_motors: bool = True, timeout_s: float = 1.0) -> None:
        """Stop the motors (SetEnable false), stop the thread and close the port."""
        if stop_motors:
            self.send(proto.SetEnable(cmd_seq=self.next_cmd_seq(), enable=False), drain=True)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        with self._lock:
            self._close_port_locked()

    @property
    def state(self) -> LinkState:
        return self._stats.state

    def stats(self) -> LinkStats:
        """A copy of the counters and latest reports."""
        with self._stats_lock:
            s = self._stats
            dec = self._decoder
            base = self._decoder_base
            copy = LinkStats(**{k: getattr(s, k) for k in s.__dataclass_fields__})
            copy.frames_received = base[0] + dec.frames_ok
            copy.crc_errors = base[1] + dec.crc_errors
            copy.framing_errors = base[2] + dec.framing_errors
            copy.bytes_discarded = base[3] + dec.bytes_discarded
            est = self._device_clock.estimate()
            copy.clock_offset_s = est.offset_s
            copy.clock_drift = est.drift
            copy.clock_resets = self._device_clock.resets
            copy.clock_continued = self._device_clock.continued
            copy.extra = dict(s.extra)
        return copy

    def hello(self) -> proto.Hello | None:
        """The device's latest Hello (cheap: no copy of the counters)."""
        return self._stats.hello

    def next_cmd_seq(self) -> int:
        """A fresh command sequence number (wraps within the protocol's range)."""
        with self._stats_lock:
            self._cmd_seq = (self._cmd_seq + 1) % proto.CMD_SEQ_MODULUS
            return self._cmd_seq

    def send(self, frame: proto.Frame, drain: bool = False) -> bool:
        """Encode and write one host->device frame; False if no port is open or it failed.

        A motor command (SetEnable, SetFrequency, SetDuty) supersedes every older one still
        waiting for its Ack: those are never resent after it (a stale SetEnable(false)
        retried after a newer SetEnable(true) would stop the motors the host just armed).
        """
        return self._send(frame, drain, retry=False)

    def _send(self, frame: proto.Frame, drain: bool, retry: bool) -> bool:
        data = proto.encode(frame)
        retried = isinstance(frame, _RETRIED)
        with self._lock:
            port = self._port
            if port is None:
                return False
            if retried:
                # Registered before the write: the reader thread may see the Ack before
                # write() returns, and an Ack for an unregistered command leaves a stale entry
                # behind that would be resent.
                with self._stats_lock:
                    if retry and frame.cmd_seq not in self._pending:
                        return False      # answered or superseded meanwhile: not resent
                    if not retry and isinstance(frame, _MOTOR):
                        for seq in [q for q, p in self._pending.items()
                                    if isinstance(p.frame, _MOTOR)]:
                            del self._pending[seq]
                            self._stats.commands_superseded += 1
                    old = self._pending.get(frame.cmd_seq)
                    self._pending[frame.cmd_seq] = _Pending(
                        frame, self._now(), old.tries + 1 if old is not None else 1)
                    if len(self._pending) > 64:
                        self._pending.pop(next(iter(self._pending)))
            try:
                port.write(data)
                if drain:
                    port.flush()
            except (serial.SerialException, OSError) as exc:
                with self._stats_lock:
                    self._stats.write_errors += 1
                    if retried and not retry:
                        self._pending.pop(frame.cmd_seq, None)
                failure = f'write failed on {self.config.port}: {exc}'
            else:
                return True
        # Reported with the port lock released: the event's handler may take its own lock,
        # which another thread may hold while it waits here to send.
        self._error(failure)
        return False

    def is_up(self) -> bool:
        return self._stats.state == LinkState.UP

    # ---------------------------------------------------------------- reader thread
    def _reader(self) -> None:
        """The thread: :meth:`_run`, and its unexpected end reported (``on_died``)."""
        try:
            self._run()
        except BaseException as exc:  # noqa: BLE001 - the thread's end, reported
            if self._stop.is_set():
                return
            where = traceback.extract_tb(exc.__traceback__)[-1]
            self.died = (f'serial reader thread stopped: {exc!r} (at '
                         f'{os.path.basename(where.filename)}:{where.lineno})')
        else:
            if self._stop.is_set():
                return
            self.died = 'serial reader thread ended unexpectedly'
        with self._stats_lock:
            self._stats.last_error = self.died
        if self._on_died is not None:
            self._on_died(self.died)

    def _run(self) -> None:
        rt = enter_realtime(self.config.realtime_priority, 'serial reader thread', 'bw_reader')
        if rt.refused:
            self._error(rt.message)
        elif rt.message:
            self._emit(EventKind.INFO, rt.message)
        while not self._stop.is_set():
            try:
                self._step()
            except Exception as exc:   # noqa: BLE001 - no fault may kill the reader
                where = traceback.extract_tb(exc.__traceback__)[-1]
                message = (f'link fault: {type(exc).__name__}: {exc} (at {where.filename}:'
                           f'{where.lineno}); reopening {self.config.port}')
                with self._stats_lock:
                    self._stats.last_error = message
                    self._stats.faults += 1
                self._emit(EventKind.FAULT, message)
                self._drop_port(LinkState.DOWN)
                self._stop.wait(self.config.reopen_period_s)

    def _step(self) -> None:
        cfg = self.config
        port = self._port
        if port is None:
            if not self._try_open():
                self._stop.wait(cfg.reopen_period_s)
            return
        try:
            data = read_available(port.fileno(), cfg.read_timeout_s)
        except (serial.SerialException, OSError, TypeError, ValueError) as exc:
            # a port closed under the reader: pyserial's fileno() raises SerialException,
            # select() a ValueError (fd -1) or OSError (EBADF); TypeError from some pyserials
            with self._stats_lock:
                self._stats.disconnects += 1
            self._timed_out = False       # gone, not silent: DOWN, then CONNECTING on return
            self._error(f'device {cfg.port} lost: {exc}')
            self._drop_port(LinkState.DOWN)
            return
        now = self._now()
        if data:
            self._handle_bytes(data, now)
        self._timers(now)

    def _try_open(self) -> bool:
        cfg = self.config
        if not os.path.exists(cfg.port):
            if not self._missing_reported:
                self._missing_reported = True     # once per outage, not every poll
                self._error(f'device path {cfg.port} does not exist (unplugged, or a wrong '
                            f'port?): link DOWN, retrying every {cfg.reopen_period_s:g} s')
            self._set_state(LinkState.DOWN)
            return False
        self._missing_reported = False
        try:
            port = serial.Serial(cfg.port, cfg.baud, timeout=cfg.read_timeout_s,
                                 write_timeout=0.2, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            self._error(f'cannot open {cfg.port}: {exc}')
            self._set_state(LinkState.DOWN)
            return False
        now = self._now()
        with self._stats_lock:
            self._retire_decoder()
            self._last_seq = None
            self._last_trips = None
            self._pending.clear()     # never resend a command from an old connection
            # the clock mapping is kept or reset by the Hello (DeviceClock.reconnect): a
            # device whose clock ran on through the outage keeps its stamps true
        with self._lock:
            self._port = port
        self._opened_at = now
        self._last_frame_at = now
        self._last_identify_at = -1e9
        self._first_identify_at = None
        self._set_state(LinkState.TIMEOUT if self._timed_out else LinkState.CONNECTING)
        return True

    def _retire_decoder(self) -> None:
        dec = self._decoder
        b = self._decoder_base
        self._decoder_base = (b[0] + dec.frames_ok, b[1] + dec.crc_errors,
                              b[2] + dec.framing_errors, b[3] + dec.bytes_discarded)
        self._decoder = proto.Decoder()

    def _close_port_locked(self) -> None:
        port = self._port
        self._port = None
        if port is not None:
            try:
                port.close()
            except (serial.SerialException, OSError):
                pass

    def _drop_port(self, new_state: LinkState) -> None:
        with self._lock:
            self._close_port_locked()
        with self._stats_lock:
            self._pending.clear()
        self._set_state(new_state)

    def _timers(self, now: float) -> None:
        cfg = self.config
        state = self._stats.state
        if state == LinkState.UP:
            if now - self._last_frame_at > cfg.silence_timeout_s:
                with self._stats_lock:
                    self._stats.timeouts += 1
                self._timed_out = True
                self._error(f'device on {cfg.port} silent for {now - self._last_frame_at:.2f} s'
                            f' (timeout {cfg.silence_timeout_s} s): reconnecting')
                self._drop_port(LinkState.TIMEOUT)
                return
            self._heartbeat_if_due(now)
        elif self._port is not None:   # CONNECTING, or TIMEOUT with the port reopened
            # The hello wait starts with the first Identify: a reader thread starved (GIL,
            # CPU) between the open and its first look here never times out unasked.
            asked = self._first_identify_at
            wait_s = cfg.boot_s + cfg.hello_timeout_s    # a board resetting on open boots first
            if asked is not None and now - asked > wait_s:
                if not self._timed_out:
                    with self._stats_lock:
                        self._stats.timeouts += 1
                        bad_version = self._decoder.last_bad_version
                    hint = '' if bad_version is None else (
                        f' (it sends protocol version {bad_version}, this host speaks '
                        f'{proto.PROTOCOL_VERSION})')
                    self._error(f'no hello from {cfg.port} within {wait_s:g} s (boot_s '
                                f'{cfg.boot_s:g} + hello_timeout_s {cfg.hello_timeout_s:g})'
                                f'{hint}: reopening')
                self._timed_out = True
                self._drop_port(LinkState.TIMEOUT)
                return
            if now - self._last_identify_at >= cfg.identify_period_s:
                self._last_identify_at = now
                if asked is None:
                    self._first_identify_at = now
                self.send(proto.Identify(cmd_seq=self.next_cmd_seq()))
        if self._pending and self._stats.state == LinkState.UP:
            self._retry(now)
        if now - self._rate_window_start >= 1.0:
            dt = now - self._rate_window_start
            with self._stats_lock:
                self._stats.sample_rate_hz = (self._rate_window_count / dt
                                              if self._rate_window_start > 0 else 0.0)
            self._rate_window_start = now
            self._rate_window_count = 0

    def _heartbeat_if_due(self, now: float) -> None:
        """Send the heartbeat when its period is up (the link UP; the caller checks)."""
        if now - self._last_heartbeat_at >= self.config.heartbeat_period_s:
            self._last_heartbeat_at = now
            if self.send(proto.Heartbeat(cmd_seq=self.next_cmd_seq())):
                with self._stats_lock:
                    self._stats.heartbeats_sent += 1

    def _retry(self, now: float) -> None:
        """Resend a command that got neither Ack nor Nack within ACK_TIMEOUT_S (twice)."""
        with self._stats_lock:
            late = [p for p in self._pending.values() if now - p.sent_at > ACK_TIMEOUT_S]
        for p in late:
            if p.tries > MAX_RETRIES:
                with self._stats_lock:
                    self._pending.pop(p.frame.cmd_seq, None)
                    self._stats.commands_lost += 1
                self._error(f'command {p.frame!r} got no reply after {p.tries} tries')
                continue
            if self._send(p.frame, False, retry=True):
                with self._stats_lock:
                    self._stats.commands_retried += 1

    def _handle_bytes(self, data: bytes, now: float) -> None:
        with self._stats_lock:
            frames = self._decoder.feed(data)
        if not frames:
            return
        self._last_frame_at = now
        arrivals = _burst_arrivals(frames, now)
        samples: list[TimedSample] = []
        for i, frame in enumerate(frames):
            if isinstance(frame, proto.Sample):
                if self._stats.state != LinkState.UP:
                    continue   # before the hello: not yet trusted (and motors are off)
                ts = self._timed_sample(frame, now, arrivals[i])
                if ts is not None:
                    samples.append(ts)
            elif isinstance(frame, proto.Status):
                with self._stats_lock:
                    self._stats.status = frame
                    last = self._last_trips
                    if last is not None and frame.watchdog_trips > last:
                        self._stats.watchdog_trips += frame.watchdog_trips - last
                    elif last is None and frame.watchdog_tripped and frame.watchdog_trips:
                        self._stats.watchdog_trips += 1   # tripped while we were away
                    self._last_trips = frame.watchdog_trips
            elif isinstance(frame, proto.Hello):
                self._handle_hello(frame, now)
            elif isinstance(frame, proto.Ack):
                with self._stats_lock:
                    self._stats.acks += 1
                    self._pending.pop(frame.cmd_seq, None)
            elif isinstance(frame, proto.Nack):
                with self._stats_lock:
                    self._stats.nacks += 1
                    pending = self._pending.pop(frame.cmd_seq, None)
                self._on_nack(frame, pending.frame if pending is not None else None)
                cmd = pending.frame if pending is not None else f'type {frame.cmd_type}'
                self._emit(EventKind.NACK, f'device refused command #{frame.cmd_seq} '
                           f'({cmd!r}): {_error_name(frame.error)}')
                with self._stats_lock:
                    self._stats.last_error = (f'device nack for command #{frame.cmd_seq}: '
                                              f'{_error_name(frame.error)}')
            else:
                with self._stats_lock:
                    self._stats.unexpected_frames += 1
        if samples:
            with self._stats_lock:
                self._stats.samples_received += len(samples)
            self._rate_window_count += len(samples)
            # A reader that fell behind (a starved process: its backlog comes in one read)
            # hands the samples on in chunks and sends each heartbeat that falls due between
            # them: the firmware's watchdog watches for a dead host, not a slow publisher.
            for k in range(0, len(samples), SAMPLE_CHUNK):
                if k and self._stats.state == LinkState.UP:
                    self._heartbeat_if_due(self._now())
                self._on_samples(samples[k:k + SAMPLE_CHUNK])

    def _timed_sample(self, frame: proto.Sample, now: float,
                      arrival: float) -> TimedSample | None:
        clock = self._device_clock
        step_backs = clock.step_backs
        host, device_s = clock.observe(frame.device_time_us, arrival)
        if clock.step_backs != step_backs:
            # The device clock stepped back without a hello: the board restarted.
            self._device_reset(f'device clock stepped back to {frame.device_time_us} us',
                               reset_clock=False)
        last = self._last_seq
        mod = self.config.seq_modulus
        if last is not None:
            step = (frame.seq - last) % mod
            if step == 0 or step > mod // 2:
                # The same or an older sequence number: a duplicate, dropped.
                with self._stats_lock:
                    self._stats.duplicate_samples += 1
                return None
            if step > 1:
                with self._stats_lock:
                    self._stats.sequence_gaps += step - 1
        self._last_seq = frame.seq
        return TimedSample(frame, host, device_s, now)

    def _handle_hello(self, hello: proto.Hello, now: float) -> None:
        state = self._stats.state
        with self._stats_lock:
            self._stats.hello = hello
        if state == LinkState.UP:
            solicited = now - self._last_identify_at < 1.0
            last = self._device_clock.last_device_us
            stepped_back = last is not None and hello.device_time_us < last and \
                last - hello.device_time_us < self._device_clock.unwrapper.modulus // 2
            if not solicited or stepped_back:
                self._device_reset(f'hello again from {self.config.port} '
                                   f'(device time {hello.device_time_us} us): board reset')
                self._request_rate(hello, now)
            return
        # CONNECTING or TIMEOUT: the device answered; the link is up.
        self._timed_out = False
        with self._stats_lock:
            self._stats.connections += 1
            if self._ever_up:
                self._stats.reconnects += 1
            self._last_seq = None
            self._device_clock.reconnect(hello.device_time_us, now)
        self._ever_up = True
        self._last_heartbeat_at = -1e9
        # Motors off until the host sends a new command: written before the state is UP, so
        # that no command accepted once UP is overtaken by it.
        self.send(proto.SetEnable(cmd_seq=self.next_cmd_seq(), enable=False))
        self._set_state(LinkState.UP)
        self._request_rate(hello, now)
        self._emit(EventKind.CONNECTED, f'connected to {self.config.port}: firmware '
                   f'{hello.firmware_version!r}, protocol {hello.protocol_version}, '
                   f'{hello.sample_rate_hz} Hz')

    def _request_rate(self, hello: proto.Hello, now: float) -> None:
        """Ask for the configured sample rate if the device runs another (it answers Hello)."""
        rate = self.config.sample_rate_hz
        if rate is not None and hello.sample_rate_hz != rate:
            self._last_identify_at = now   # the Hello that follows is expected
            self.send(proto.SetSampleRate(cmd_seq=self.next_cmd_seq(), sample_rate_hz=rate))

    def _device_reset(self, message: str, reset_clock: bool = True) -> None:
        with self._stats_lock:
            self._last_seq = None
            self._last_trips = None
            self._pending.clear()     # the board forgot them: motors off until a new command
            if reset_clock:
                self._device_clock.reset()
        # The disarm goes out before the reset is visible (counter, event): a command sent by
        # another thread in answer to the reset is written after it and is never overtaken.
        self.send(proto.SetEnable(cmd_seq=self.next_cmd_seq(), enable=False))
        with self._stats_lock:
            self._stats.device_resets += 1
            self._stats.last_error = message
        self._emit(EventKind.RESET, message)

    # ---------------------------------------------------------------- helpers
    def _set_state(self, state: LinkState) -> None:
        old = self._stats.state
        if old == state:
            return
        with self._stats_lock:
            self._stats.state = state
        self._on_event(LinkEvent(EventKind.STATE, f'link {old.name} -> {state.name} '
                                 f'({self.config.port})', state, old))

    def _error(self, message: str) -> None:
        with self._stats_lock:
            self._stats.last_error = message
        self._emit(EventKind.ERROR, message)

    def _emit(self, kind: EventKind, message: str) -> None:
        self._on_event(LinkEvent(kind, message))


def _burst_arrivals(frames: list[proto.Frame], now: float) -> list[float]:
    """Latest possible arrival of each frame of one read (all received by ``now``).

    A sample stamped ``d`` by the device was taken no later than ``(d_last - d)`` before the
    burst's last sample ``d_last``, which had arrived by ``now``: its arrival bound is
    ``now - (d_last - d)`` (a bound the clock mapping may use like a receive time), taken
    at the fastest plausible crystal (``_BURST_RATE``) so that it is never too early. A Hello
    or a counter step of 1 s or more (a reset) breaks the burst.
    """
    out = [now] * len(frames)
    last_us: int | None = None
    for i in range(len(frames) - 1, -1, -1):
        frame = frames[i]
        if not isinstance(frame, proto.Sample):
            if isinstance(frame, proto.Hello):
                last_us = None
            continue
        if last_us is None:
            last_us = frame.device_time_us
            continue
        step_us = (last_us - frame.device_time_us) % DEVICE_US_MODULUS
        if step_us >= 1_000_000:
            last_us = frame.device_time_us     # not one burst: start a new one here
            continue
        out[i] = now - step_us * 1e-6 * _BURST_RATE
    return out


def _error_name(code: object) -> str:
    name = getattr(code, 'name', None)
    return name if isinstance(name, str) else str(code)


#: A command without Ack/Nack after this long is resent (the device answers within ~2 ms).
ACK_TIMEOUT_S = 0.1
MAX_RETRIES = 2
#: Host seconds per device second at the fastest plausible crystal (DeviceClock.max_drift).
_BURST_RATE = 1.0 - 2e-3
#: Commands that are resent when unanswered (heartbeats and identifies repeat anyway).
_RETRIED = (proto.SetEnable, proto.SetFrequency, proto.SetDuty, proto.SetSampleRate)
#: Commands that set the motors' state: a newer one supersedes an unanswered older one.
_MOTOR = (proto.SetEnable, proto.SetFrequency, proto.SetDuty)


@dataclass
class _Pending:
    frame: proto.Frame
    sent_at: float
    tries: int
