"""The live twin's record (batwing_sim.live_record): what a replay needs besides the bag's rig
samples to recompute the live twin exactly: the samples it never got, the late orbit searches.
"""

from __future__ import annotations

import math

import pytest

from batwing_sim.crank import MAX_MISSED, MeasuredTwin, RigSample
from batwing_sim.live_record import LiveRecord, RecordNews
from batwing_sim.params import load_params

TWO_PI = 2.0 * math.pi


def _rig(seconds: float, f_hz: float = 3.2, rate_hz: int = 500, seq0: int = 40):
    """A crank at f_hz with a slow rate ripple (not a constant: the crank estimator's window
    matters), stamps from 1.7e18 ns, seqs from seq0."""
    out = []
    for k in range(int(seconds * rate_hz)):
        t = k / rate_hz
        th = TWO_PI * f_hz * t + 0.3 * math.sin(TWO_PI * 0.7 * t)
        out.append(RigSample(1_700_000_000_000_000_000 + round(t * 1e9), seq0 + k,
                             th % TWO_PI, t, 0.1, -0.1))
    return out


def _run(samples):
    twin = MeasuredTwin(load_params(None))
    return twin, [twin.step(rs) for rs in samples]


def _by_seq(out):
    return {s.seq: (s.q.tolist(), s.qd.tolist()) for s in out if s is not None}


@pytest.mark.parametrize('lost', [(300, 320), (700, 900)], ids=['bridged', 'restart'])
def test_a_replay_skipping_what_the_live_twin_missed_equals_it(lost):
    """The live twin lost a stretch of rig samples that the bag has (20 samples: bridged; 200:
    more than bridge_max_s, a restart); the replay of the bag's full stream, skipping the
    samples its record places, gives its samples exactly; without the record it differs."""
    rig = _rig(3.0)
    a, b = lost
    live, live_out = _run(rig[:a] + rig[b:])
    rec = LiveRecord.of(live)
    assert rec.missed == [(rig[a - 1].seq, rig[a - 1].stamp_ns, rig[b].seq, rig[b].stamp_ns)]
    text = rec.encode()
    back = LiveRecord.decode(text)
    assert back == rec
    keys = {(r.seq, r.stamp_ns): i for i, r in enumerate(rig)}
    skip, unplaced = back.skipped(keys)
    assert skip == set(range(a, b)) and unplaced == 0
    _, replayed = _run([r for i, r in enumerate(rig) if i not in skip])
    assert _by_seq(replayed) == _by_seq(live_out)
    _, full = _run(rig)
    later = [s for s in _by_seq(full) if s >= rig[b].seq]
    assert any(_by_seq(full)[s] != _by_seq(live_out)[s] for s in later)


def test_the_record_is_bounded_and_says_what_it_dropped():
    rig = _rig(2 * (MAX_MISSED + 7) / 500 + 0.1, seq0=0)
    kept = [r for i, r in enumerate(rig) if i % 2 == 0][:MAX_MISSED + 7]     # every other
    twin, _ = _run(kept)
    rec = LiveRecord.of(twin)
    assert len(rec.missed) == MAX_MISSED and rec.missed_dropped == 6
    assert LiveRecord.decode(rec.encode()).missed_dropped == 6
    assert rec.describe().startswith(f'{MAX_MISSED + 6} seq gaps')


def test_an_empty_record_is_false_and_a_merge_adds_without_repeating():
    assert not LiveRecord()
    r1 = LiveRecord([(1, 10, 5, 50)], 0, {2: 17})
    r2 = LiveRecord([(1, 10, 5, 50), (9, 90, 12, 120)], 0, {3: -1})
    r1.merge(r2)
    assert r1.missed == [(1, 10, 5, 50), (9, 90, 12, 120)] and r1.late == {2: 17, 3: -1}
    assert r1.describe() == ('2 seq gaps in the rig samples the live twin took; 2 orbit '
                             'searches it was late for (1 taken later, 1 never)')


def test_a_gap_whose_neighbours_the_bag_lacks_is_counted_not_placed():
    rec = LiveRecord([(1, 10, 5, 50), (7, 70, 6, 60)])
    skip, unplaced = rec.skipped({(1, 10): 0, (5, 50): 4, (6, 60): 5, (7, 70): 6})
    assert skip == {1, 2, 3} and unplaced == 1      # the second one's order is backwards


@pytest.mark.parametrize('text, words', [
    ('not json', 'not JSON'), ('{"v": 2}', 'unknown version'), ('[1]', 'unknown version'),
    ('{"v": 1, "missed": [[1, 2, 3]]}', r'not \(seq, stamp, seq, stamp\)'),
    ('{"v": 1, "late": [["a", 1]]}', 'malformed entry'),
])
def test_a_malformed_record_is_refused_with_what_is_wrong(text, words):
    with pytest.raises(ValueError, match=words):
        LiveRecord.decode(text)


def test_record_news_wakes_once_per_change_and_publishes_nothing_while_empty():
    """sim_node's use (RecordNews): a real MeasuredTwin over a rig stream with one seq gap;
    the rig-drive side hears the change once, the executor side takes the status once."""
    rig = _rig(1.0)
    twin = MeasuredTwin(load_params(None))
    news = RecordNews()
    woken = []
    for i, rs in enumerate(rig[:200] + rig[220:]):
        twin.step(rs)
        if news.changed(twin):
            woken.append(i)
        if i == 150:                          # nothing to say yet: no status
            assert not news.unsaid(twin) and news.take(twin) is None
    assert woken == [200]                     # the sample after the gap, once
    assert news.unsaid(twin)
    message, value = news.take(twin)
    assert LiveRecord.decode(value).missed == [(rig[199].seq, rig[199].stamp_ns,
                                                rig[220].seq, rig[220].stamp_ns)]
    assert 'for batwing-twin-replay' in message
    assert not news.unsaid(twin) and not news.changed(twin)
