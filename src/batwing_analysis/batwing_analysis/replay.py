"""The measured-drive twin recomputed from a bag (``batwing-twin-replay``, ``batwing-analyze``).

:func:`read_drive` takes from a bag its rig samples (/batwing/motor_currents, in the bag's
order), the sim_node parameters it recorded (custom_data ``batwing.parameters.sim_node``,
read by recorder_node from the node) and its recorded twin messages (/batwing/sim/*, as CDR
bytes). :func:`replay_bag` runs the rig samples through the twin's engine
(:mod:`batwing_sim.replay`, with the recorded parameters, else sim.yaml's), hands each twin
sample's CDR bytes to a sink (the bag writer of batwing-twin-replay) and, when the bag has a
recorded twin, pairs the two and compares them field by field.

**Where it starts.** A twin sample is paired with its rig sample by equal (seq, stamp); the
recorded twin samples paired so are the *measured* ones (the command schedule's, before the
first rig crank angle or in a fallback, stamp on a grid of their own). The live twin takes the
first rig samples while the command schedule has published a later stamp already, and drops
their output (sim_node ``measured_dropped_overlap``), but its state advanced through them: on a
loaded machine that was 235 samples once. So the replay starts at the rig sample the live twin
started on, found from the first recorded measured twin sample (its stamp minus its
``device_time_s``, the twin's time since its first sample), if that reproduces it; else at the
first measured sample's own rig sample or the nearest earlier one that does (at most
:data:`LOOKBACK` back). A bag without a recorded measured twin starts at its first rig
sample.

**Pairing.** sim/motor_currents by (seq, stamp); the other topics, which carry no seq, by
stamp among the measured samples' stamps. Identical bytes are equal in every field; where the
bytes differ both messages are deserialized and every numeric field compared (NaN equal to
NaN), strings and names for equality.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
import json
import math
from pathlib import Path
import struct
import time
from typing import Any, Callable

import numpy as np
import yaml

from batwing_analysis.bagio import BagFile, CURRENT_TOPICS, CurrentSeries, deserialize, typestore
from batwing_analysis.errors import BagError
from batwing_common.stamps import nanoseconds, stamp_ns

RIG_TOPIC = CURRENT_TOPICS['rig']
DIAGNOSTICS = '/diagnostics'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
#: sim_node's own /diagnostics status (its counters)
TWIN_STATUS = 'sim_node: twin'
TWIN_CURRENTS = CURRENT_TOPICS['twin']
PARAMETERS_KEY = 'batwing.parameters.sim_node'
#: how many rig samples before the first recorded measured twin sample the start may lie
LOOKBACK = 50
#: recorded measured twin samples a start candidate must reproduce
START_PROBE = 5
_STAMP = struct.Struct('<iI')


class NoDriveError(BagError):
    """A bag without rig samples that carry a crank angle: nothing to drive the twin."""


class ReplayError(BagError):
    """The bag's sim_node parameters cannot drive the replay (names the parameter)."""


@dataclass
class DriveBag:
    """What a replay takes from a bag."""

    path: Path
    rig: list[Any]                          # batwing_sim.crank.RigSample, in the bag's order
    rig_log_ns: list[int]                   # their log times in the bag
    parameters: dict[str, Any] | None       # sim_node's, as recorded; None: not recorded
    recorded: dict[str, list[tuple[int, int | None, bytes]]]  # topic -> (stamp, seq, CDR)
    types: dict[str, str]                   # topic -> message type, as the bag has it
    store: Any                              # the bag's type store (its own definitions first)
    #: the live twin's record (batwing_sim.live_record) from the bag's /diagnostics, None:
    #: none recorded; ``live_note`` says what was wrong with an unreadable one
    live: Any = None
    live_note: str = ''
    #: the last 'sim_node: twin' /diagnostics values the bag has (the live twin's counters)
    live_counters: dict[str, str] = field(default_factory=dict)

    @property
    def has_twin(self) -> bool:
        return bool(self.recorded.get(TWIN_CURRENTS))


def _custom_data(bag: Path) -> dict[str, str]:
    try:
        doc = yaml.safe_load((bag / 'metadata.yaml').read_text(encoding='utf-8')) or {}
    except (OSError, yaml.YAMLError):
        return {}
    info = doc.get('rosbag2_bagfile_information') or {}
    return dict(info.get('custom_data') or {})


def _stamp_ns(raw: bytes) -> int:
    """header.stamp of a stamped message's CDR (little-endian; the header comes first)."""
    if raw[1] != 1:
        raise ValueError('big-endian CDR')
    sec, nsec = _STAMP.unpack_from(raw, 4)
    return nanoseconds(sec, nsec)


def read_drive(path: str | Path) -> DriveBag:
    """The rig samples, recorded sim_node parameters and recorded twin of a bag.

    BagNotFoundError, TruncatedBagError, WrongTypeError, MissingTopicError (no rig topic) or
    NoDriveError (no rig sample with a crank angle), each naming the bag."""
    from batwing_sim.crank import RigSample
    from batwing_sim.replay import TWIN_TOPICS
    want = {RIG_TOPIC: 'batwing_msgs/msg/MotorCurrents', **dict(TWIN_TOPICS)}
    with BagFile(path) as reader:
        bag = reader.path
        reader.check_types(want)
        types = {t: ty for t, (ty, _) in reader.topics.items()}
        reader.require([RIG_TOPIC])
        store = reader.store
        rig, rig_log = [], []
        recorded: dict[str, list] = {t: [] for t, _ in TWIN_TOPICS if t in types}
        live = _LiveReader()
        diag = {DIAGNOSTICS} if types.get(DIAGNOSTICS) == DIAGNOSTICS_TYPE else set()
        # the rig's and the twin's currents decoded; the other twin topics kept as CDR
        for topic, log_ns, raw, m in reader.messages(
                {*want, *diag}, decode=(RIG_TOPIC, TWIN_CURRENTS, DIAGNOSTICS)):
            if topic == DIAGNOSTICS:
                live.add(m)
            elif topic == RIG_TOPIC:
                rig.append(RigSample(stamp_ns(m.header.stamp), int(m.seq),
                                     float(m.flap_phase_rad), float(m.device_time_s),
                                     float(m.upstroke_raw_a), float(m.downstroke_raw_a)))
                rig_log.append(log_ns)
            elif topic == TWIN_CURRENTS:
                recorded[topic].append((stamp_ns(m.header.stamp), int(m.seq), bytes(raw)))
            else:
                recorded[topic].append((_stamp_ns(raw), None, bytes(raw)))
    if not any(math.isfinite(r.phase_rad) for r in rig):
        raise NoDriveError(f"bag '{bag}' has no rig sample with a crank angle on {RIG_TOPIC} "
                           f'({len(rig)} samples, flap_phase_rad NaN in all): nothing drives '
                           f'the twin')
    return DriveBag(bag, rig, rig_log, recorded_parameters(bag), recorded, types, store,
                    live.record, live.note, live.counters)


class _LiveReader:
    """The live twin's record and last counters from the bag's /diagnostics messages."""

    def __init__(self) -> None:
        self.record: Any = None
        self.note = ''
        self.counters: dict[str, str] = {}

    def add(self, msg: Any) -> None:
        from batwing_sim.live_record import KEY, LiveRecord, STATUS_NAME
        for st in msg.status:
            if st.name == TWIN_STATUS:
                self.counters = {kv.key: kv.value for kv in st.values}
            elif st.name == STATUS_NAME:
                text = next((kv.value for kv in st.values if kv.key == KEY), '')
                try:
                    rec = LiveRecord.decode(text)
                except ValueError as exc:
                    self.note = f'a live record in /diagnostics is unreadable ({exc})'
                    continue
                if self.record is None:
                    self.record = rec
                else:
                    self.record.merge(rec)


def recorded_parameters(bag: Path) -> dict[str, Any] | None:
    """The sim_node parameters the recorder wrote into the bag (PARAMETERS_KEY), or None when
    there are none or they are not JSON."""
    text = _custom_data(bag).get(PARAMETERS_KEY)
    if not text:
        return None
    try:
        return json.loads(text)
    except ValueError:
        return None


# ------------------------------------------------------------------------------ comparison
def _flatten(msg: Any, prefix: str, num: dict[str, float], other: dict[str, Any]) -> None:
    for f in fields(msg):
        v = getattr(msg, f.name)
        name = f'{prefix}{f.name}'
        if is_dataclass(v):
            _flatten(v, name + '.', num, other)
        elif isinstance(v, np.ndarray) and v.dtype.kind in 'fiu':
            for i, x in enumerate(v.tolist()):
                num[f'{name}[{i}]'] = float(x)
        elif isinstance(v, (float, int)) and not isinstance(v, bool):
            num[name] = float(v)
        elif isinstance(v, (list, tuple)) and v and is_dataclass(v[0]):
            for i, x in enumerate(v):
                _flatten(x, f'{name}[{i}].', num, other)
        else:
            other[name] = v.tolist() if isinstance(v, np.ndarray) else v


def flatten(store: Any, raw: bytes, msgtype: str) -> tuple[dict[str, float], dict[str, Any]]:
    """Every field of a message: numbers by path (``wrench.force.x``, ``q[2]``), the rest
    (strings, names, booleans) apart."""
    num: dict[str, float] = {}
    other: dict[str, Any] = {}
    _flatten(deserialize(store, raw, msgtype), '', num, other)
    return num, other


def _diff(a: float, b: float) -> float:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    d = abs(a - b)
    return d if math.isfinite(d) else math.inf


@dataclass
class TopicDiff:
    """The largest difference per field of one topic over its paired samples."""

    msgtype: str
    paired: int = 0
    identical: int = 0                       # pairs with identical bytes
    max_abs: dict[str, float] = field(default_factory=dict)
    mismatched: dict[str, int] = field(default_factory=dict)   # non-numeric fields unequal

    padding_only: int = 0                    # pairs whose bytes differ in padding only
    #: per message length: the byte positions that a pair equal in every field had different
    #: (CDR alignment padding, which rclpy's serialisation leaves uninitialised)
    _padding: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def add(self, rec_store: Any, rep_store: Any, rec: bytes, rep: bytes) -> None:
        self.paired += 1
        if rec == rep:
            self.identical += 1
            if self.max_abs:
                return
        elif self.max_abs and len(rec) == len(rep) and len(rec) in self._padding:
            differ = np.frombuffer(rec, np.uint8) != np.frombuffer(rep, np.uint8)
            if not np.any(differ & ~self._padding[len(rec)]):
                self.padding_only += 1
                return
        na, oa = flatten(rec_store, rec, self.msgtype)
        nb, ob = flatten(rep_store, rep, self.msgtype)
        equal = True
        for k in na.keys() | nb.keys():
            d = _diff(na[k], nb[k]) if k in na and k in nb else math.inf
            equal &= d == 0.0
            if d > self.max_abs.get(k, -1.0):
                self.max_abs[k] = d
        for k in oa.keys() | ob.keys():
            if oa.get(k) != ob.get(k):
                equal = False
                self.mismatched[k] = self.mismatched.get(k, 0) + 1
        if equal and len(rec) == len(rep):      # what differs here is no field's byte
            differ = np.frombuffer(rec, np.uint8) != np.frombuffer(rep, np.uint8)
            pad = self._padding.get(len(rec))
            self._padding[len(rec)] = differ if pad is None else (pad | differ)

    def largest(self) -> tuple[str, float]:
        if not self.max_abs:
            return '', 0.0
        k = max(self.max_abs, key=lambda f: self.max_abs[f])
        return k, self.max_abs[k]


@dataclass
class Comparison:
    """The replay against the bag's recorded twin."""

    recorded: int                 # recorded twin samples (sim/motor_currents)
    recorded_measured: int        # of them paired with a rig sample of the bag
    paired: int                   # of those with a replayed sample
    recorded_unpaired: int        # recorded measured samples the replay did not produce
    replayed_unpaired: int        # replayed samples without a recorded one
    topics: dict[str, TopicDiff]
    #: those, as runs of consecutive replayed samples: (first rig seq, last, how many)
    unpaired_runs: list[tuple[int, int, int]] = field(default_factory=list)

    def largest(self) -> tuple[str, str, float]:
        out = ('', '', 0.0)
        for t, d in self.topics.items():
            f, v = d.largest()
            if v > out[2] or not out[0]:
                out = (t, f, v)
        return out

    def equal(self, tolerance: float) -> bool:
        return (self.recorded_unpaired == 0 and self.paired > 0
                and self.largest()[2] <= tolerance
                and not any(d.mismatched for d in self.topics.values()))

    def as_dict(self) -> dict[str, Any]:
        return {'recorded_twin_samples': self.recorded,
                'recorded_measured_twin_samples': self.recorded_measured,
                'paired': self.paired, 'recorded_without_replayed': self.recorded_unpaired,
                'replayed_without_recorded': self.replayed_unpaired,
                'replayed_without_recorded_runs': [list(r) for r in self.unpaired_runs[:100]],
                'largest': dict(zip(('topic', 'field', 'abs_difference'), self.largest())),
                'topics': {t: {'type': d.msgtype, 'paired': d.paired,
                               'identical_bytes': d.identical,
                               'padding_bytes_differ_only': d.padding_only,
                               'max_abs_difference': dict(sorted(d.max_abs.items())),
                               'mismatched_fields': d.mismatched}
                           for t, d in self.topics.items()}}


@dataclass
class ReplayResult:
    """What a replay of a bag did."""

    bag: Path
    config: Any                   # batwing_sim.replay.ReplayConfig
    config_source: str            # 'recorded' or 'sim.yaml defaults'
    rig_samples: int              # rig samples in the bag
    start_index: int              # the replay's first rig sample (index in the bag's order)
    start_note: str
    counters: Any                 # batwing_sim.crank.MeasuredCounters
    events: list[str]
    comparison: Comparison | None
    seconds: float                # wall time of the replay pass (steady clock)
    live_note: str = 'none recorded'  # what the replay took from the live twin's record
    skipped: int = 0              # rig samples of the bag the live twin never got: skipped
    live_counters: dict[str, str] = field(default_factory=dict)   # its last /diagnostics

    @property
    def samples_in(self) -> int:
        return int(self.counters.samples_in)

    @property
    def samples_out(self) -> int:
        return int(self.counters.samples_out)

    def summary_line(self) -> str:
        n = self.counters
        rate = self.samples_in / self.seconds if self.seconds > 0 else math.inf
        return (f'replay: {n.samples_in} rig samples in, {n.samples_out} twin samples out, '
                f'{n.gaps} gaps ({n.samples_missing} samples missing), {n.restarts} restarts, '
                f'{n.divergences} divergences, {n.no_phase} without crank angle, '
                f'{n.duplicates} duplicates; {self.seconds:.2f} s ({rate:.0f} samples/s)')

    def live_line(self) -> str:
        """The live twin's record and its last counters, for people."""
        c = self.live_counters
        counters = ', '.join(f'{k} {c[k]}' for k in LIVE_COUNTERS if k in c)
        return (f'live twin: record {self.live_note}; its last /diagnostics: '
                f'{counters or "none in the bag"}')

    def as_dict(self, tolerance: float | None = None) -> dict[str, Any]:
        from dataclasses import asdict
        doc = {'bag': str(self.bag), 'sim_node_parameters': self.config_source,
               'parameters': self.config.values, 'rig_samples': self.rig_samples,
               'start_index': self.start_index, 'start': self.start_note,
               'counters': asdict(self.counters), 'events': self.events[:100],
               'live_record': self.live_note, 'skipped_rig_samples': self.skipped,
               'live_counters': {k: self.live_counters[k] for k in LIVE_COUNTERS
                                 if k in self.live_counters},
               'seconds': self.seconds,
               'comparison': self.comparison.as_dict() if self.comparison else None}
        if tolerance is not None and self.comparison is not None:
            doc['tolerance'] = tolerance
            doc['equal'] = self.comparison.equal(tolerance)
        return doc


def config_of(drive: DriveBag) -> tuple[Any, str]:
    """(ReplayConfig, 'recorded' | 'sim.yaml defaults'); ReplayError naming a bad value."""
    from batwing_sim.replay import ReplayConfig, ReplayConfigError
    try:
        cfg = ReplayConfig.from_parameters(drive.parameters)
    except ReplayConfigError as exc:
        raise ReplayError(f"bag '{drive.path}': {exc}") from None
    return cfg, ('recorded' if drive.parameters is not None else 'sim.yaml defaults')


Sink = Callable[[int, int, int, tuple[bytes, ...], Any], None]


def rig_index(drive: DriveBag) -> dict[tuple[int, int], int]:
    """(seq, stamp_ns) -> the index of the bag's first rig sample with it."""
    keys: dict[tuple[int, int], int] = {}
    for i, r in enumerate(drive.rig):
        keys.setdefault((r.seq, r.stamp_ns), i)
    return keys


class _Recorded:
    """The recorded twin indexed for pairing."""

    def __init__(self, drive: DriveBag) -> None:
        self.rig_keys = rig_keys = rig_index(drive)
        cur = drive.recorded.get(TWIN_CURRENTS, [])
        self.total = len(cur)
        self.currents: dict[tuple[int, int], bytes] = {}
        self.first_index: int | None = None
        for stamp, seq, raw in cur:
            key = (int(seq), stamp)
            if key in rig_keys and key not in self.currents:
                self.currents[key] = raw
                if self.first_index is None:
                    self.first_index = rig_keys[key]
        stamps = {k[1] for k in self.currents}
        self.by_stamp: dict[str, dict[int, bytes]] = {}
        for topic, rows in drive.recorded.items():
            if topic == TWIN_CURRENTS:
                continue
            d: dict[int, bytes] = {}
            for stamp, _, raw in rows:
                if stamp in stamps:
                    d.setdefault(stamp, raw)
            self.by_stamp[topic] = d

    def get(self, topic: str, seq: int, stamp: int) -> bytes | None:
        if topic == TWIN_CURRENTS:
            return self.currents.get((seq, stamp))
        return self.by_stamp.get(topic, {}).get(stamp)


def _reproduces(drive: DriveBag, cfg: Any, rec: _Recorded, j: int, i0: int,
                tolerance: float, skip: set[int]) -> bool:
    """Does a replay started at rig sample j give the recorded twin samples from i0 on?"""
    from batwing_sim.replay import Replay, TwinCdr
    rp, cdr = Replay(cfg, drive.live), TwinCdr(cfg)
    topics = [t for t, _ in cfg.topics()]
    rep_store = typestore(())
    seen = 0
    for i in range(j, len(drive.rig)):
        if i in skip:
            continue
        rs = drive.rig[i]
        s = rp.step(rs)
        if s is None:
            continue
        key = (rs.seq, rs.stamp_ns)
        if key not in rec.currents:
            continue
        for topic, data in zip(topics, cdr(s, rs.stamp_ns)):
            raw = rec.get(topic, rs.seq, rs.stamp_ns)
            if raw is None or raw == data:
                continue
            d = TopicDiff(drive.types.get(topic, ''))
            d.add(drive.store, rep_store, raw, data)
            if d.largest()[1] > tolerance or d.mismatched:
                return False
        seen += 1
        if seen >= START_PROBE:
            return True
    return seen > 0


def _live_origin(drive: DriveBag, rec: _Recorded, i0: int) -> tuple[int | None, float | None]:
    """(the rig sample the live twin started on, its time 0: an index of drive.rig or None;
    how long before the bag's first rig sample it started [s], when the recorder missed that
    start, else None), from the first recorded measured twin sample: its device_time_s is the
    twin's time since then, so that sample's stamp minus it is the first sample's stamp (to
    1 us, float rounding). (None, None) when the recorded sample does not say."""
    r = drive.rig[i0]
    raw = rec.currents.get((r.seq, r.stamp_ns))
    if raw is None:
        return None, None
    try:
        t = float(deserialize(drive.store, raw, 'batwing_msgs/msg/MotorCurrents').device_time_s)
    except Exception:  # noqa: BLE001 - an unreadable message: no origin, the search goes on
        return None, None
    if not (math.isfinite(t) and t >= 0.0):
        return None, None
    origin_ns = r.stamp_ns - round(t * 1e9)
    first = min(x.stamp_ns for x in drive.rig)
    if origin_ns < first - 1000:
        return None, (first - origin_ns) * 1e-9     # before the bag's first rig sample
    for j in range(i0, -1, -1):
        d = drive.rig[j].stamp_ns - origin_ns
        if abs(d) <= 1000 and math.isfinite(drive.rig[j].phase_rad):
            return j, None
        if d < -1000:
            break
    return None, None


def replay_bag(drive: DriveBag, tolerance: float = 1e-9, sink: Sink | None = None
               ) -> ReplayResult:
    """Replay ``drive``; each twin sample goes to ``sink(log_ns, stamp_ns, seq, payloads,
    sample)`` (payloads: CDR bytes per topic of ``config.topics()``); compared with the
    recorded twin if the bag has one."""
    from batwing_sim.replay import Replay, TwinCdr
    cfg, source = config_of(drive)
    rec = _Recorded(drive) if drive.has_twin else None
    skip, live_note = _live_skips(drive, rec)
    start, note = 0, 'the first rig sample (the bag has no recorded twin)'
    if rec is not None and rec.first_index is None:
        note = ('the first rig sample (no recorded twin sample has the seq and stamp of a rig '
                'sample: the recorded twin is the command schedule)')
    elif rec is not None:
        i0 = rec.first_index
        start = i0
        note = f'rig seq {drive.rig[i0].seq}, paired with the first recorded measured twin sample'
        origin, missed_start = _live_origin(drive, rec, i0)
        candidates = ([origin] if origin is not None else []) + [
            j for j in range(i0, max(-1, i0 - LOOKBACK - 1), -1) if j != origin]
        for j in candidates:
            if _reproduces(drive, cfg, rec, j, i0, tolerance, skip):
                start = j
                if j < i0:
                    note = (f'rig seq {drive.rig[j].seq}, {i0 - j} rig samples before the first '
                            f'recorded measured twin sample (the live twin took them but '
                            f'published nothing for them: its command schedule had published '
                            f'a later stamp)')
                break
        else:
            note += ' (it does not reproduce the recorded twin, nor does any of the '
            note += f'{LOOKBACK} rig samples before it)'
            if missed_start is not None:
                note += (f'; the live twin started {missed_start:.3f} s before the bag\'s first '
                         f'rig sample: the recorder missed its start, so no replay of this bag '
                         f'can equal it')
    topics = [t for t, _ in cfg.topics()]
    diffs = {t: TopicDiff(drive.types.get(t, ty)) for t, ty in cfg.topics()
             if rec is not None and t in drive.recorded}
    rep_store = typestore(()) if diffs else None
    rp, cdr = Replay(cfg, drive.live), TwinCdr(cfg)
    paired = replayed_unpaired = n_out = 0
    runs: list[list[int]] = []       # [first seq, last seq, count, index of the last out]
    used: set[tuple[int, int]] = set()
    log = drive.rig_log_ns
    t0 = time.perf_counter()
    for i in range(start, len(drive.rig)):
        if i in skip:
            continue
        rs = drive.rig[i]
        s = rp.step(rs)
        if s is None:
            continue
        payloads = cdr(s, rs.stamp_ns)
        if sink is not None:
            sink(log[i], rs.stamp_ns, rs.seq, payloads, s)
        if rec is None:
            continue
        key = (rs.seq, rs.stamp_ns)
        if key not in rec.currents or key in used:
            replayed_unpaired += 1
            if runs and runs[-1][3] == n_out - 1:
                runs[-1][1:] = [rs.seq, runs[-1][2] + 1, n_out]
            else:
                runs.append([rs.seq, rs.seq, 1, n_out])
            n_out += 1
            continue
        n_out += 1
        used.add(key)
        paired += 1
        for topic, data in zip(topics, payloads):
            raw = rec.get(topic, rs.seq, rs.stamp_ns)
            if raw is not None and topic in diffs:
                diffs[topic].add(drive.store, rep_store, raw, data)
    seconds = time.perf_counter() - t0
    comparison = None
    if rec is not None:
        comparison = Comparison(rec.total, len(rec.currents), paired,
                                len(rec.currents) - paired, replayed_unpaired, diffs,
                                [(a, b, n) for a, b, n, _ in runs])
    return ReplayResult(drive.path, cfg, source, len(drive.rig), start, note, rp.counters,
                        rp.events, comparison, seconds, live_note, len(skip),
                        dict(drive.live_counters))


#: the live twin's /diagnostics counters a replay reports (what it did that a bag shows only
#: as its consequences)
LIVE_COUNTERS = ('rig_samples_missing', 'rig_gaps_bridged', 'measured_restarts',
                 'command_fallbacks', 'measured_dropped_overlap', 'orbit_search_late',
                 'orbit_moves', 'drive_stalls', 'drive_longest_stall_s')


def _live_skips(drive: DriveBag, rec: Any) -> tuple[set[int], str]:
    """The bag's rig samples the live twin never got (its live record) and a note on what the
    replay takes from that record."""
    live = drive.live
    if live is None:
        return set(), drive.live_note or 'none recorded'
    keys = rec.rig_keys if rec is not None else rig_index(drive)
    skip, unplaced = live.skipped(keys)
    note = (f'{live.describe()}: replayed as the live twin ran ({len(skip)} rig samples of the '
            f'bag it never got skipped'
            + (f', {unplaced} gaps whose neighbours are not in the bag not placed' if unplaced
               else '') + ')')
    if drive.live_note:
        note += f'; {drive.live_note}'
    return skip, note


class SeriesSink:
    """Collects the replayed twin as the arrays batwing-analyze reads from a bag."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.tip: list[tuple] = []
        self.q: list[Any] = []

    def __call__(self, log_ns: int, stamp_ns: int, seq: int, payloads: tuple[bytes, ...],
                 s: Any) -> None:
        t = stamp_ns * 1e-9
        self.rows.append((t, seq, float(s.upstroke_current_a), float(s.downstroke_current_a),
                          float(s.phase_rad) if s.running else math.nan))
        self.tip.append((t, *s.tip.tolist()))
        self.q.append(s.q.tolist())

    def currents(self) -> CurrentSeries:
        a = np.array(self.rows, dtype=float).reshape(-1, 5)
        return CurrentSeries(TWIN_CURRENTS + ' (replayed)', a[:, 0], a[:, 1].astype(np.int64),
                             a[:, 2], a[:, 3], a[:, 2].copy(), a[:, 3].copy(), 0.0, 0,
                             a[:, 4], 'twin')


__all__ = ['Comparison', 'DriveBag', 'NoDriveError', 'ReplayError', 'ReplayResult',
           'SeriesSink', 'TopicDiff', 'flatten', 'read_drive', 'replay_bag']
