"""Read batwing rosbag2 bags (MCAP or sqlite3) with rosbags: no ROS runtime needed.

The one bag reader of the house. :class:`BagFile` opens a bag (its path checked, a cut-short
or corrupt file refused), lists its topics, checks their types and yields the messages of the
topics asked for, decoded or as CDR bytes, turning a failure mid-file into one
TruncatedBagError. :func:`read_bag` (batwing-analyze), ``batwing_fit.record.read_rig_bag``
(batwing-fit) and ``batwing_analysis.replay.read_drive`` (batwing-twin-replay) read through it.

Message types come from rosbags' Jazzy type store, the batwing_msgs definitions (installed
share/ or the source tree) and any definitions the bag embeds. Bad bags raise
:class:`~batwing_analysis.errors.BagError` subclasses naming the file and what is wrong.
Topic names are the nodes' relative names (batwing_common.topics) in the graph's namespace.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
import os
from pathlib import Path
import sqlite3
from typing import Any, Collection, Iterable, Iterator, Mapping

import numpy as np
from numpy.typing import NDArray

from batwing_common import topics as names
from batwing_common.stamps import stamp_s
from batwing_analysis.errors import BagError, BagNotFoundError, MissingTopicError, \
    StampOrderError, TruncatedBagError, WrongTypeError

# The full names as bags record them: the nodes' relative names (batwing_common.topics) in the
# batwing namespace that the launch file and batwing-run set (batwing_common.topics.NAMESPACE).
CURRENT_TOPICS = {s: names.full(t) for s, t in names.CURRENTS.items()}
LOWPASS_TOPICS = {s: names.full(t) for s, t in names.LOWPASS.items()}
RETURN_MAP_TOPIC = names.full(names.ANALYSIS_RETURN_MAP)
COMPARISON_TOPIC = names.full(names.ANALYSIS_COMPARISON)
FLAP_COMMAND_TOPIC = names.full(names.FLAP_COMMAND)
TIP_TOPIC = names.full(names.SIM_TIP)
JOINT_STATES_TOPIC = names.full(names.SIM_JOINT_STATES)
RIG_STATUS_TOPIC = names.full(names.RIG_STATUS)
MSGS_PACKAGE = 'batwing_msgs'
#: the type each topic read here must have
EXPECTED_TYPES = {
    **{t: 'batwing_msgs/msg/MotorCurrents' for t in CURRENT_TOPICS.values()},
    **{t: 'batwing_msgs/msg/MotorCurrents' for t in LOWPASS_TOPICS.values()},
    RETURN_MAP_TOPIC: 'batwing_msgs/msg/ReturnMap',
    COMPARISON_TOPIC: 'batwing_msgs/msg/CycleComparison',
    FLAP_COMMAND_TOPIC: 'batwing_msgs/msg/FlapCommand',
    RIG_STATUS_TOPIC: 'batwing_msgs/msg/RigStatus',
    TIP_TOPIC: 'geometry_msgs/msg/PointStamped',
    JOINT_STATES_TOPIC: 'sensor_msgs/msg/JointState',
}


@dataclass
class CurrentSeries:
    """A MotorCurrents stream: header stamps [s], sequence numbers and currents [A]."""

    topic: str
    t: NDArray[np.float64]
    seq: NDArray[np.int64]
    upstroke: NDArray[np.float64]
    downstroke: NDArray[np.float64]
    upstroke_filtered: NDArray[np.float64]
    downstroke_filtered: NDArray[np.float64]
    filter_cutoff_hz: float
    filter_order: int
    phase: NDArray[np.float64] | None = None     # flap_phase_rad [rad], NaN where unknown
    source: str = ''                             # MotorCurrents.source: "rig" or "twin"

    def __len__(self) -> int:
        return int(self.t.size)

    def sample_rate_hz(self) -> float:
        """Rate from the median sample interval (NaN with fewer than 2 samples)."""
        if self.t.size < 2:
            return float('nan')
        dt = float(np.median(np.diff(self.t)))
        return 1.0 / dt if dt > 0 else float('nan')


@dataclass
class PublishedPeak:
    """The newest peak a recorded ReturnMap announced."""

    signal: str
    time_s: float
    value: float
    peak_count: int
    stroke: str = ''     # ReturnMap.stroke ('' in bags recorded before the field existed)


@dataclass
class BagData:
    path: Path
    storage: str
    topics: dict[str, tuple[str, int]]            # topic -> (type, message count)
    currents: dict[str, CurrentSeries] = field(default_factory=dict)
    lowpass: dict[str, CurrentSeries] = field(default_factory=dict)
    published_peaks: list[PublishedPeak] = field(default_factory=list)
    comparisons: list[dict[str, Any]] = field(default_factory=list)
    flap_commands: list[tuple[float, bool, float]] = field(default_factory=list)  # t, on, Hz
    flap_command_ramps_s: list[float] = field(default_factory=list)  # FlapCommand.ramp_s
    tip: NDArray[np.float64] | None = None          # (n, 4): t, x, y, z
    joint_t: NDArray[np.float64] | None = None
    joint_names: list[str] = field(default_factory=list)
    joint_positions: NDArray[np.float64] | None = None  # (n, n_joints)
    #: one line per thing done to the current streams as read (order_samples, bound_samples)
    notes: list[str] = field(default_factory=list)


def msg_dirs() -> list[Path]:
    """Where batwing_msgs .msg files may be: installed share/ dirs, then the source tree."""
    dirs = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / MSGS_PACKAGE / 'msg')
    here = Path(__file__).resolve()
    for up in here.parents[:4]:
        dirs.append(up / 'src' / MSGS_PACKAGE / 'msg')
        dirs.append(up / MSGS_PACKAGE / 'msg')
    return [d for d in dirs if d.is_dir()]


def typestore(connections: Iterable[Any] = ()) -> Any:
    """rosbags type store: ROS 2 Jazzy types plus batwing_msgs from its .msg files.

    ``connections``: a bag's; the definitions it embeds come first, so a bag recorded before
    a batwing message gained fields (e.g. ReturnMap.stroke) is read with its own definition.
    """
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    _register_bag_definitions(store, connections)
    dirs = msg_dirs()
    if dirs:
        types: dict[str, Any] = {}
        for f in sorted(dirs[0].glob('*.msg')):
            name = f'{MSGS_PACKAGE}/msg/{f.stem}'
            if name not in store.fielddefs:
                types.update(get_types_from_msg(f.read_text(), name))
        store.register({k: v for k, v in types.items() if k not in store.fielddefs})
    return store


def _register_bag_definitions(store: Any, connections: Iterable[Any]) -> None:
    """Add the types a bag embeds that the store does not know yet."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import get_types_from_idl, get_types_from_msg
    for c in connections:
        if (c.msgtype in store.fielddefs or c.msgdef is None
                or not str(c.msgdef.data or '').strip()):
            continue
        try:
            if c.msgdef.format == MessageDefinitionFormat.MSG:
                store.register(get_types_from_msg(c.msgdef.data, c.msgtype))
            elif c.msgdef.format == MessageDefinitionFormat.IDL:
                store.register(get_types_from_idl(c.msgdef.data))
        except Exception:  # noqa: BLE001 - an unreadable definition only loses that topic
            pass


def deserialize(store: Any, raw: bytes | memoryview, msgtype: str) -> Any:
    """CDR bytes to a message, accepting the trailing slack that rmw leaves.

    rmw_fastrtps serializes some messages (e.g. a JointState with empty velocity or effort)
    with up to 8 bytes of padding after the last field; rosbags' ``deserialize_cdr`` refuses
    more than 3. The fields are parsed the same either way, so the slack is ignored.
    """
    from rosbags.serde import SerdeError
    try:
        return store.deserialize_cdr(raw, msgtype)
    except SerdeError as exc:
        if 'size mismatch' not in str(exc):
            raise
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
    message, pos = func(raw[4:], 0, msgdef.cls, store)
    if pos + 4 > len(raw) or len(raw) - (pos + 4) > 16:
        raise SerdeError(f'CDR message size mismatch for {msgtype!r}: parsed {pos + 4} of '
                         f'{len(raw)} bytes')
    return message


def check_bag_path(path: Path) -> None:
    """BagNotFoundError unless ``path`` is a bag directory with its metadata.yaml;
    TruncatedBagError for one whose recording was not closed (storage files, no metadata)."""
    if not path.exists():
        raise BagNotFoundError(f"bag '{path}' does not exist")
    if path.is_file():
        if path.suffix in ('.mcap', '.db3'):
            raise BagNotFoundError(
                f"'{path}' is a storage file: pass the bag directory '{path.parent}'")
        raise BagNotFoundError(f"'{path}' is not a rosbag2 bag directory")
    if not (path / 'metadata.yaml').exists():
        data = sorted(p.name for p in path.iterdir() if p.suffix in ('.mcap', '.db3'))
        if data:
            raise TruncatedBagError(
                f"bag '{path}' has {data} but no metadata.yaml: the recording was not closed "
                f"(recorder killed?); recover it first: batwing-bag-recover '{path}'")
        raise BagNotFoundError(f"'{path}' is not a rosbag2 bag (no metadata.yaml)")


def open_reader(bag: Path) -> Any:
    """An open rosbags Reader of ``bag``; BagNotFoundError or TruncatedBagError naming it."""
    from rosbags.rosbag2 import Reader
    from rosbags.rosbag2.errors import ReaderError

    check_bag_path(bag)
    try:
        reader = Reader(bag)
        reader.open()
    except ReaderError as exc:
        raise TruncatedBagError(
            f"bag '{bag}' is truncated or corrupt (cannot be opened): {exc}; "
            f"try batwing-bag-recover '{bag}'") from None
    except (sqlite3.DatabaseError, OSError, EOFError, ValueError) as exc:
        raise TruncatedBagError(
            f"bag '{bag}' is truncated or corrupt: {type(exc).__name__}: {exc}; "
            f"try batwing-bag-recover '{bag}'") from None
    return reader


class BagFile:
    """One open bag: its topics, their types, its messages (a context manager).

    ``topics``: every topic of the bag, ``topic -> (type, message count)``. :meth:`messages`
    yields ``(topic, log time [ns], CDR bytes, message)`` of the topics asked for in the bag's
    order, the message decoded (the bag's own definitions first: :func:`typestore`) or None
    where not asked for; a failure of the file or of a decode mid-way becomes one
    TruncatedBagError saying after how many messages. BagNotFoundError or TruncatedBagError
    when the bag cannot be opened."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._reader = open_reader(self.path)
        self.topics: dict[str, tuple[str, int]] = {}
        for c in self._reader.connections:
            n = self.topics.get(c.topic, (c.msgtype, 0))[1] + c.msgcount
            self.topics[c.topic] = (c.msgtype, n)
        self._store: Any = None

    def __enter__(self) -> BagFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        try:
            self._reader.close()
        except Exception:  # noqa: BLE001 - closing a broken file loses nothing more
            pass

    @property
    def store(self) -> Any:
        """The bag's type store (its embedded definitions first, then Jazzy and batwing_msgs)."""
        if self._store is None:
            self._store = typestore(self._reader.connections)
        return self._store

    @property
    def storage(self) -> str:
        """'mcap', 'sqlite3' or 'unknown' (:func:`storage_of`)."""
        return storage_of(self.path)

    def check_types(self, expected: Mapping[str, str] = EXPECTED_TYPES) -> None:
        """WrongTypeError for the first topic of ``expected`` the bag has with another type."""
        for c in self._reader.connections:
            want = expected.get(c.topic)
            if want is not None and c.msgtype != want:
                raise WrongTypeError(str(self.path), c.topic, c.msgtype, want)

    def require(self, topics: Iterable[str]) -> None:
        """MissingTopicError naming the topics of ``topics`` the bag lacks."""
        missing = [t for t in topics if t not in self.topics]
        if missing:
            raise MissingTopicError(str(self.path), missing, sorted(self.topics))

    def messages(self, topics: Collection[str], decode: bool | Collection[str] = True
                 ) -> Iterator[tuple[str, int, bytes, Any]]:
        """``(topic, log_ns, raw, message)`` of ``topics`` in the bag's order; ``decode``:
        all (True), none (False: message None) or the topics to decode."""
        conns = [c for c in self._reader.connections if c.topic in topics]
        read = 0
        it = self._reader.messages(connections=conns)
        while True:
            try:
                conn, log_ns, raw = next(it)
                want = decode if isinstance(decode, bool) else conn.topic in decode
                msg = deserialize(self.store, raw, conn.msgtype) if want else None
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - any failure mid-file: a broken file
                raise TruncatedBagError(
                    f"bag '{self.path}' is truncated or corrupt after {read} messages: "
                    f"{type(exc).__name__}: {exc}; try batwing-bag-recover "
                    f"'{self.path}'") from None
            read += 1
            yield conn.topic, int(log_ns), raw, msg


def topic_rates(bag: Path) -> dict[str, tuple[int, float | None]]:
    """Per topic: message count and mean rate over its own span (first to last message, log
    time) [Hz], None with fewer than two messages (batwing-run's summary, batwing-analyze)."""
    spans: dict[str, list[int]] = {}
    with BagFile(bag) as b:
        for topic, t_ns, _, _ in b.messages(b.topics, decode=False):
            s = spans.setdefault(topic, [t_ns, t_ns, 0])
            s[0], s[1], s[2] = min(s[0], t_ns), max(s[1], t_ns), s[2] + 1
    return {name: (n, (n - 1) / ((t1 - t0) / 1e9) if n > 1 and t1 > t0 else None)
            for name, (t0, t1, n) in spans.items()}


def read_bag(path: str | Path, require_currents: bool = True) -> BagData:
    """Read the batwing topics of a bag into arrays.

    Raises BagNotFoundError, TruncatedBagError (cut-short or corrupt files) or, when
    ``require_currents``, MissingTopicError if neither current topic is in the bag.
    """
    with BagFile(path) as bag:
        bag.check_types()
        topics = bag.topics
        wanted_currents = [t for t in CURRENT_TOPICS.values() if t in topics]
        if require_currents and not wanted_currents:
            raise MissingTopicError(str(bag.path), list(CURRENT_TOPICS.values()),
                                    sorted(topics))
        data = BagData(path=bag.path, storage=bag.storage, topics=topics)
        wanted = set(wanted_currents) | {t for t in LOWPASS_TOPICS.values() if t in topics}
        wanted |= {t for t in (RETURN_MAP_TOPIC, COMPARISON_TOPIC, TIP_TOPIC,
                               JOINT_STATES_TOPIC, FLAP_COMMAND_TOPIC) if t in topics}
        rows: dict[str, list[Any]] = {t: [] for t in wanted}
        log_times: list[float] = []      # of the flap commands [s]
        for topic, log_ns, _, msg in bag.messages(wanted):
            rows[topic].append(msg)
            if topic == FLAP_COMMAND_TOPIC:
                log_times.append(log_ns * 1e-9)
    for source, topic in CURRENT_TOPICS.items():
        if rows.get(topic):
            cs = _currents(topic, rows[topic])
            idx, notes = order_samples(cs.t, cs.seq, f'{source} ({topic})')
            cs = _take(cs, idx)
            notes += bound_samples(cs, f'{source} ({topic})')
            data.currents[source] = cs
            data.notes += notes
    for source, topic in LOWPASS_TOPICS.items():
        if rows.get(topic):
            data.lowpass[source] = _currents(topic, rows[topic])
    for m in rows.get(RETURN_MAP_TOPIC, []):
        if len(m.peak_values):
            data.published_peaks.append(PublishedPeak(
                m.signal, stamp_s(m.peak_times[-1]), float(m.peak_values[-1]), m.peak_count,
                str(getattr(m, 'stroke', ''))))
    for m, t_log in zip(rows.get(FLAP_COMMAND_TOPIC, []), log_times):
        t_cmd = stamp_s(m.header.stamp) or t_log     # an unstamped command: when it was logged
        data.flap_commands.append((t_cmd, bool(m.enable), float(m.frequency_hz)))
        data.flap_command_ramps_s.append(float(m.ramp_s))
    for m in rows.get(COMPARISON_TOPIC, []):
        data.comparisons.append({k: getattr(m, k) for k in (
            'signal', 'cycle_start_s', 'cycle_period_s', 'phase_lag_s', 'phase_lag_rad',
            'amplitude_ratio', 'rig_mean_a', 'twin_mean_a')})
        # fields a bag recorded before they existed lacks (read with its own definition)
        data.comparisons[-1].update(
            rms_difference_a=float(getattr(m, 'rms_difference_a', float('nan'))),
            correlation=float(getattr(m, 'correlation', float('nan'))),
            waveform_basis=str(getattr(m, 'waveform_basis', '')))
    if rows.get(TIP_TOPIC):
        data.tip = np.array([[stamp_s(m.header.stamp), m.point.x, m.point.y, m.point.z]
                             for m in rows[TIP_TOPIC]])
    if rows.get(JOINT_STATES_TOPIC):
        js = rows[JOINT_STATES_TOPIC]
        names = list(js[0].name)
        data.joint_names = names
        data.joint_t = np.array([stamp_s(m.header.stamp) for m in js])
        pos = np.full((len(js), len(names)), np.nan)
        for i, m in enumerate(js):
            if list(m.name) == names and len(m.position) == len(names):
                pos[i] = m.position
        data.joint_positions = pos
    return data


def storage_of(bag: Path) -> str:
    """'mcap', 'sqlite3' (by the bag directory's storage files) or 'unknown'."""
    if any(bag.glob('*.mcap')):
        return 'mcap'
    if any(bag.glob('*.db3')):
        return 'sqlite3'
    return 'unknown'


def message_source(msg: Any) -> str:
    """The source ("rig" or "twin") of a MotorCurrents message: its ``source`` field, or, in a
    bag recorded before that field existed (read with the bag's own definition, which lacks
    it), the ``header.frame_id`` that then carried the source."""
    return str(getattr(msg, 'source', '') or msg.header.frame_id)


def _currents(topic: str, msgs: list[Any]) -> CurrentSeries:
    n = len(msgs)
    cols = np.empty((6, n))
    seq = np.empty(n, dtype=np.int64)
    for i, m in enumerate(msgs):
        cols[0, i] = stamp_s(m.header.stamp)
        cols[1, i] = m.upstroke_raw_a
        cols[2, i] = m.downstroke_raw_a
        cols[3, i] = m.upstroke_filtered_a
        cols[4, i] = m.downstroke_filtered_a
        cols[5, i] = m.flap_phase_rad
        seq[i] = m.seq
    last = msgs[-1]
    return CurrentSeries(topic, cols[0], seq, cols[1], cols[2], cols[3], cols[4],
                         float(last.filter_cutoff_hz), int(last.filter_order), cols[5],
                         message_source(last))


SEQ_MODULUS = 1 << 32


def order_samples(t: NDArray[np.float64], seq: NDArray[np.int64], name: str
                  ) -> tuple[NDArray[np.int64], list[str]]:
    """The order in which a stream's samples are analysed, and one line per thing done.

    The analysis reads the stamps (not the bag's log times). A stream is taken as it is when
    its stamps strictly increase. Otherwise, as documented (batwing_analysis README):

    * duplicated samples (the same sequence number and stamp as one before) are dropped, and
      are not sequence gaps;
    * samples only out of order in the bag (sorted by stamp, their sequence numbers advance)
      are sorted by stamp;
    * stamps that do not advance at all (all equal), or that go back against the sequence
      numbers (reversed, a stretch stepped back) are refused: StampOrderError, one line.
    """
    n = t.size
    idx = np.arange(n)
    notes: list[str] = []
    if n < 2 or bool(np.all(np.diff(t) > 0)):
        return idx, notes
    # duplicates: a (seq, stamp) pair seen before
    pairs = np.stack([seq.astype(np.float64), t])
    _, first = np.unique(pairs, axis=1, return_index=True)
    if first.size < n:
        keep = np.zeros(n, dtype=bool)
        keep[first] = True
        idx = idx[keep]
        notes.append(f'{name}: {n - idx.size} duplicated samples (the sequence number and '
                     f'stamp of one before) dropped; not counted as sequence gaps')
    tt = t[idx]
    if bool(np.all(np.diff(tt) > 0)):
        return idx, notes
    if float(np.ptp(tt)) == 0.0:
        raise StampOrderError(f'{name}: all {tt.size} samples carry one stamp ({tt[0]:.9f} s): '
                              f'the stamps do not advance; refused (not a time series)')
    steps = np.diff(tt)
    back = np.flatnonzero(steps <= 0)
    order = np.argsort(tt, kind='stable')
    st, ss = tt[order], seq[idx][order]
    seq_steps = (np.diff(ss) % SEQ_MODULUS)
    agree = bool(np.all(np.diff(st) > 0)) and bool(np.all((seq_steps > 0)
                                                          & (seq_steps < SEQ_MODULUS // 2)))
    worst = int(back[np.argmin(steps[back])])
    what = (f'{back.size} of {tt.size - 1} stamp steps do not advance (the largest back '
            f'{-steps[worst]:.6g} s, after seq {int(seq[idx][worst])})')
    if not agree:
        raise StampOrderError(f'{name}: {what} and the sequence numbers disagree with the '
                              f'stamps (reversed, stepped back or repeated stamps): refused')
    notes.append(f'{name}: {what} in the bag order; sorted by stamp (the sequence numbers '
                 f'agree)')
    return idx[order], notes


def _take(cs: CurrentSeries, idx: NDArray[np.int64]) -> CurrentSeries:
    if idx.size == cs.t.size and bool(np.all(idx == np.arange(idx.size))):
        return cs
    return replace(cs, t=cs.t[idx], seq=cs.seq[idx], upstroke=cs.upstroke[idx],
                   downstroke=cs.downstroke[idx], upstroke_filtered=cs.upstroke_filtered[idx],
                   downstroke_filtered=cs.downstroke_filtered[idx],
                   phase=None if cs.phase is None else cs.phase[idx])


def bound_samples(cs: CurrentSeries, name: str) -> list[str]:
    """Currents beyond the physical range (pipeline.MAX_ABS_BY_UNIT, |I| > 30 A) or
    infinite become NaN (skipped and counted by the analysis as NaN); one line if any."""
    from batwing_analysis.pipeline import MAX_ABS_BY_UNIT
    top = MAX_ABS_BY_UNIT['A']
    bad = 0
    for field_name in ('upstroke', 'downstroke', 'upstroke_filtered', 'downstroke_filtered'):
        x = getattr(cs, field_name)
        wild = np.isinf(x) | (np.abs(np.where(np.isfinite(x), x, 0.0)) > top)
        if wild.any():
            x[wild] = np.nan
            if field_name in ('upstroke', 'downstroke'):
                bad += int(np.count_nonzero(wild))
    if not bad:
        return []
    return [f'{name}: {bad} current values beyond the physical range (|I| > {top:g} A, or '
            f'infinite) skipped as NaN']


def require_topics(data: BagData, topics: Iterable[str]) -> None:
    """Raise MissingTopicError naming the topics of ``topics`` the bag lacks."""
    missing = [t for t in topics if t not in data.topics]
    if missing:
        raise MissingTopicError(str(data.path), missing, sorted(data.topics))


__all__ = ['BagData', 'BagError', 'BagFile', 'CurrentSeries', 'PublishedPeak',
           'check_bag_path', 'deserialize', 'message_source', 'open_reader', 'order_samples',
           'read_bag', 'require_topics', 'storage_of', 'topic_rates', 'typestore']
