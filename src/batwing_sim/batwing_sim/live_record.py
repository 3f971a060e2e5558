"""What the live measured twin did that the bag's rig samples alone do not say, so that
``batwing-twin-replay`` recomputes it exactly, without ROS.

The measured twin's output is a function of the rig samples it took and of one timing: when a
background orbit search it was late for came in (:mod:`batwing_sim.orbit_follow`). A bag holds
the rig samples *the recorder* took; the live twin can have missed some that the recorder has
(a DDS loss under load), and only the live twin knows when it took a late search. sim_node
keeps both here and publishes them in /diagnostics (status ``sim_node: live record``, only once
there is something to say, at once when it changes), which the bag records; the replay reads
them back (batwing_analysis.replay) and

- skips the rig samples that lie, in the bag's order, between the two the live twin took on
  each side of a seq gap (``missed``: (seq, stamp_ns) of each), and
- takes each late search at the cycle the live twin took it (``late``: search ordinal ->
  cycle, -1 never).

A replay so reproduces the recorded twin; it says how many samples it skipped and why.
Tests: src/batwing_sim/test/test_sim_live_record.py.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import json
from typing import Any

#: the /diagnostics status that carries the record, and its key
STATUS_NAME = 'sim_node: live record'
KEY = 'record'
VERSION = 1


@dataclass
class LiveRecord:
    """The live twin's record (module docstring)."""

    #: (seq, stamp_ns) of the rig sample before each seq gap the live twin saw, and after it
    missed: list[tuple[int, int, int, int]] = field(default_factory=list)
    missed_dropped: int = 0          # gaps beyond what was kept
    #: orbit search ordinal -> the cycle the live twin took it at (-1: never)
    late: dict[int, int] = field(default_factory=dict)

    @classmethod
    def of(cls, twin: Any) -> LiveRecord:
        """From a :class:`batwing_sim.crank.MeasuredTwin` (its follower's late searches)."""
        fol = twin.follower
        return cls(list(twin.missed), int(twin.missed_dropped),
                   dict(fol.taken_late) if fol is not None else {})

    def __bool__(self) -> bool:
        return bool(self.missed or self.missed_dropped or self.late)

    def encode(self) -> str:
        """Compact JSON (the /diagnostics value)."""
        return json.dumps({'v': VERSION, 'missed': [list(m) for m in self.missed],
                           'missed_dropped': self.missed_dropped,
                           'late': sorted([k, c] for k, c in self.late.items())},
                          separators=(',', ':'))

    @classmethod
    def decode(cls, text: str) -> LiveRecord:
        """The record from :meth:`encode`'s text; ValueError saying what is wrong."""
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise ValueError(f'live record is not JSON ({exc})') from None
        if not isinstance(doc, dict) or doc.get('v') != VERSION:
            raise ValueError(f'live record of an unknown version: {str(text)[:80]!r}')
        try:
            missed = [tuple(int(x) for x in m) for m in doc.get('missed', [])]
            late = {int(k): int(c) for k, c in doc.get('late', [])}
            dropped = int(doc.get('missed_dropped', 0))
        except (TypeError, ValueError) as exc:
            raise ValueError(f'live record with a malformed entry ({exc})') from None
        if any(len(m) != 4 for m in missed):
            raise ValueError('live record: a missed entry is not (seq, stamp, seq, stamp)')
        return cls(missed, dropped, late)  # type: ignore[arg-type]

    def merge(self, other: LiveRecord) -> None:
        """Add another record's entries (several messages of one run, or a restarted node)."""
        seen = set(self.missed)
        self.missed += [m for m in other.missed if m not in seen]
        self.missed_dropped = max(self.missed_dropped, other.missed_dropped)
        self.late.update(other.late)

    def skipped(self, keys: dict[tuple[int, int], int]) -> tuple[set[int], int]:
        """The indices of the bag's rig samples the live twin never got, given the bag's
        (seq, stamp_ns) -> index; and how many gaps could not be placed (a neighbour not in
        the bag)."""
        out: set[int] = set()
        unplaced = 0
        for seq_a, st_a, seq_b, st_b in self.missed:
            a, b = keys.get((seq_a, st_a)), keys.get((seq_b, st_b))
            if a is None or b is None or b <= a:
                unplaced += 1
                continue
            out.update(range(a + 1, b))
        return out, unplaced

    def describe(self) -> str:
        """One line for people."""
        parts = []
        if self.missed or self.missed_dropped:
            parts.append(f'{len(self.missed) + self.missed_dropped} seq gaps in the rig samples '
                         f'the live twin took')
        if self.late:
            taken = sum(c >= 0 for c in self.late.values())
            parts.append(f'{len(self.late)} orbit searches it was late for ({taken} taken '
                         f'later, {len(self.late) - taken} never)')
        return '; '.join(parts) or 'nothing'


def version(twin: Any) -> tuple[int, int, int]:
    """Changes whenever the record of ``twin`` (a MeasuredTwin) does; three lengths, cheap
    enough for every rig sample."""
    fol = twin.follower
    return (len(twin.missed), twin.missed_dropped,
            len(fol.taken_late) if fol is not None else 0)


class RecordNews:
    """When the record is news: sim_node's rig-drive thread asks :meth:`changed` after each
    sample (True: wake the executor), the executor publishes :meth:`take` (the status's
    message and value, or None while the record is empty) and asks :meth:`unsaid` when woken.
    The twin's lock is the caller's to hold around :meth:`take`."""

    def __init__(self) -> None:
        self._seen = self._said = (0, 0, 0)

    def changed(self, twin: Any) -> bool:
        now = version(twin)
        if now == self._seen:
            return False
        self._seen = now
        return True

    def unsaid(self, twin: Any) -> bool:
        return version(twin) != self._said

    def take(self, twin: Any) -> tuple[str, str] | None:
        self._said = version(twin)
        rec = LiveRecord.of(twin)
        if not rec:
            return None
        return f'for batwing-twin-replay: {rec.describe()}', rec.encode()


__all__ = ['KEY', 'LiveRecord', 'RecordNews', 'STATUS_NAME', 'version']
