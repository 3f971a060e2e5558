"""The reference bags of bags/ (bags/README.md), read offline with rosbags: no ROS runtime.

Each bag is a batwing-run of the hardware-free rig with the twin at one flapping frequency
(bags/reference.yaml). Checked: topics and types; the sample streams at the nominal rates the
nodes ran with (their parameters, recorded in the bag's custom_data) within 2 %, from the
sources' own stamps; no sequence gaps; the live analysis figures recorded in the bag (peaks per
cycle, comparison cycle frequency, rig/twin amplitude ratio) within the stated bands; the
offline analysis of the recorded currents by today's batwing_analysis (one peak per stroke per
cycle, settled, at the flapping frequency); the raw currents' swing, rig against twin; and the
twin's tip path over one cycle crossing itself (an 8) at 2.5 and 3.5 Hz and not at 1.5 Hz, by a
polyline self-intersection count independent of the twin's own detector.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from batwing_sim.analysis import figure_eight_crossings, polyline_self_intersections
from batwing_common.topics import ANALYSIS_COMPARISON, ANALYSIS_RETURN_MAP, FLAP_COMMAND, \
    MOTOR_CURRENTS, RIG_STATUS, SIM_JOINT_STATES, SIM_MOTOR_CURRENTS, SIM_TIP, full
from batwing_common.stamps import stamp_s

BAGS = Path(__file__).resolve().parents[1] / 'bags'
SPEC = yaml.safe_load((BAGS / 'reference.yaml').read_text())

TYPES = {
    full(FLAP_COMMAND): 'batwing_msgs/msg/FlapCommand',
    full(MOTOR_CURRENTS): 'batwing_msgs/msg/MotorCurrents',
    full(RIG_STATUS): 'batwing_msgs/msg/RigStatus',
    full(SIM_JOINT_STATES): 'sensor_msgs/msg/JointState',
    full(SIM_TIP): 'geometry_msgs/msg/PointStamped',
    full(SIM_MOTOR_CURRENTS): 'batwing_msgs/msg/MotorCurrents',
    full(ANALYSIS_RETURN_MAP): 'batwing_msgs/msg/ReturnMap',
    full(ANALYSIS_COMPARISON): 'batwing_msgs/msg/CycleComparison',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
}


class Bag:
    """A reference bag, deserialized with the definitions embedded in it."""

    def __init__(self, path: Path) -> None:
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        meta = yaml.safe_load((path / 'metadata.yaml').read_text())
        self.info = meta['rosbag2_bagfile_information']
        self.custom = self.info.get('custom_data') or {}
        store = get_typestore(Stores.EMPTY)
        self.msgs: dict[str, list] = {}
        with Reader(path) as reader:
            for conn in reader.connections:
                store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            self.types = {c.topic: c.msgtype for c in reader.connections}
            for conn, t, raw in reader.messages():
                self.msgs.setdefault(conn.topic, []).append(
                    (t, store.deserialize_cdr(raw, conn.msgtype)))

    def params(self, node: str) -> dict:
        return json.loads(self.custom[f'batwing.parameters.{node}'])

    def stamps(self, topic: str) -> np.ndarray:
        return np.array([stamp_s(m.header.stamp)
                         for _, m in self.msgs[topic]])

    def reached_hz(self) -> float:
        """The rig's flapping frequency after the start-up, from its own crank angles (the
        unwrapped flap_phase_rad against the stamps, a line fit): what the crank reached,
        which a saturated drive holds below the command."""
        since = self.flapping_since_s()
        t = self.stamps(full(MOTOR_CURRENTS))
        ph = np.array([m.flap_phase_rad for _, m in self.msgs[full(MOTOR_CURRENTS)]])
        sel = (t > since) & np.isfinite(ph)
        return float(np.polyfit(t[sel], np.unwrap(ph[sel]) / (2 * np.pi), 1)[0])

    def flapping_since_s(self) -> float:
        """Stamp time of the first flap command plus the settling allowance."""
        t, m = self.msgs[full(FLAP_COMMAND)][0]
        return stamp_s(m.header.stamp) + SPEC['settle_s']


@pytest.fixture(scope='module', params=sorted(SPEC['bags']))
def ref(request):
    path = BAGS / request.param
    assert (path / 'metadata.yaml').is_file(), \
        f'{path} missing: regenerate with bags/make_reference_bags.sh'
    return request.param, SPEC['bags'][request.param], Bag(path)


def test_topics_and_types(ref) -> None:
    _, _, bag = ref
    assert bag.info['version'] == 9
    for topic, msgtype in TYPES.items():
        assert bag.types.get(topic) == msgtype, topic
        assert bag.msgs.get(topic), f'{topic} empty'


@pytest.mark.parametrize(('topic', 'node', 'param'), [
    (full(MOTOR_CURRENTS), 'driver_node', 'sample_rate_hz'),
    (full(SIM_MOTOR_CURRENTS), 'sim_node', 'publish_rate_hz'),
    (full(SIM_JOINT_STATES), 'sim_node', 'publish_rate_hz'),
    (full(SIM_TIP), 'sim_node', 'publish_rate_hz'),
])
def test_rates_within_2_percent_of_nominal(ref, topic, node, param) -> None:
    _, _, bag = ref
    nominal = float(bag.params(node)[param])
    t = bag.stamps(topic)
    rate = (len(t) - 1) / (t[-1] - t[0])
    assert rate == pytest.approx(nominal, rel=SPEC['rate_tolerance']), \
        f'{topic}: {rate:.1f} Hz, nominal {nominal:.1f} Hz'


@pytest.mark.parametrize('topic', [full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS)])
def test_no_sequence_gaps(ref, topic) -> None:
    _, _, bag = ref
    seq = np.array([m.seq for _, m in bag.msgs[topic]], dtype=np.int64)
    steps = np.diff(seq) % 2**32
    assert np.all(steps == 1), f'{topic}: gaps after seq {seq[:-1][steps != 1][:5]}'
    status = bag.msgs[full(RIG_STATUS)][-1][1]
    assert status.sequence_gaps == 0 and status.crc_errors == 0


@pytest.mark.parametrize('source', ['twin', 'rig'])
def test_whole_number_of_current_peaks_per_cycle(ref, source) -> None:
    _, spec, bag = ref
    f0 = bag.reached_hz()
    since = bag.flapping_since_s()
    tol = SPEC['frequency_tolerance']
    # peaks per flapping cycle, from the return maps' peak counts over the steady part: the
    # currents repeat every cycle, so each map has the same whole number of peaks per cycle;
    # one exactly where the map is a stroke's (ReturnMap.stroke, issue 16: one peak per stroke
    # per cycle); bags recorded before the field existed have one map per signal, whose peaks
    # the dominance rule picked (one or two per cycle)
    counts: dict[tuple[str, str], list[tuple[float, int]]] = {}
    for _, m in bag.msgs[full(ANALYSIS_RETURN_MAP)]:
        t_peak = stamp_s(m.peak_times[-1]) if m.peak_times else 0
        if t_peak > since:
            counts.setdefault((m.signal, getattr(m, 'stroke', '')), []).append(
                (t_peak, m.peak_count))
    per_cycle = {}
    for signal in (f'{source}/upstroke', f'{source}/downstroke'):
        maps = {k: c for k, c in counts.items() if k[0] == signal}
        assert maps, f'no return maps of {signal} after the start-up'
        for key, c in maps.items():
            assert len(c) >= 3, f'too few return maps of {key} after the start-up'
            (t0, n0), (t1, n1) = c[0], c[-1]
            per_cycle[key] = (n1 - n0) / (t1 - t0) / f0
    off = {k: v for k, v in per_cycle.items()
           if round(v) < 1 or abs(v - round(v)) > tol * round(v)
           or (k[1] in ('upstroke', 'downstroke', 'section') and round(v) != 1)}
    assert not off, f'peaks per cycle not a whole number (within {tol:.0%}): {off}'


_OFFLINE: dict[str, dict] = {}


def _offline(name: str) -> dict:
    """batwing-analyze's analysis of a reference bag (the installed analysis.yaml)."""
    if name not in _OFFLINE:
        from batwing_analysis.bagio import read_bag
        from batwing_analysis.offline import analyze, default_params_file
        from batwing_analysis.pipeline import AnalysisConfig
        cfg = AnalysisConfig.from_params_file(default_params_file())
        _OFFLINE[name] = analyze(read_bag(BAGS / name), cfg).signals_doc()
    return _OFFLINE[name]


@pytest.mark.slow
@pytest.mark.parametrize('source', ['twin', 'rig'])
def test_offline_one_peak_per_stroke_per_cycle_settled(ref, source) -> None:
    """Issue 16: the recorded currents carry the flap phase, so each motor's peaks are
    assigned to strokes: per stroke one peak per flapping cycle after the start-up, the map
    settled onto one cluster (period 1) at the flapping frequency within 1 %."""
    name, spec, bag = ref
    f0 = bag.reached_hz()
    since = bag.flapping_since_s()
    t_end = bag.stamps(full(MOTOR_CURRENTS))[-1]
    signals = _offline(name)
    for motor in ('upstroke', 'downstroke'):
        s = signals[f'{source}/{motor}']
        assert s['flap_phase_known'] and s['primary'] == motor
        assert '' not in s['maps'], f'{source}/{motor}: peaks of unknown phase'
        for stroke in ('upstroke', 'downstroke'):
            m = s['maps'][stroke]
            t = np.asarray(m['peaks']['time_s'])
            late = int(np.count_nonzero(t > since))
            cycles = (t_end - since) * f0
            assert abs(late - cycles) <= 1.5, (motor, stroke, late, cycles)
            fig = m['figures']
            assert fig['settled'] and fig['period'] == 1, (motor, stroke, fig)
            assert fig['mean_cycle_frequency_hz'] == pytest.approx(f0, rel=0.01), (motor, stroke)


def test_rig_twin_comparison_within_bands(ref) -> None:
    _, spec, bag = ref
    f0 = bag.reached_hz()
    since = bag.flapping_since_s()
    tol = SPEC['frequency_tolerance']
    # the rig/twin comparison runs cycle by cycle at the flapping frequency
    up = [m for _, m in bag.msgs[full(ANALYSIS_COMPARISON)]
          if m.cycle_start_s > since and m.signal == 'upstroke']
    assert up, 'no rig/twin comparison after the start-up'
    f_cmp = 1.0 / float(np.median([m.cycle_period_s for m in up]))
    assert f_cmp == pytest.approx(f0, rel=tol), f'comparison cycles at {f_cmp:.3f} Hz'
    lo, hi = SPEC['amplitude_ratio_band']
    ratio = float(np.median([m.amplitude_ratio for m in up]))
    assert lo <= ratio <= hi, f'rig/twin amplitude ratio {ratio:.3f} outside [{lo}, {hi}]'


def test_the_rig_reaches_the_command_unless_its_drive_saturates(ref) -> None:
    """The rig's crank reaches the commanded frequency within 1 % where reference.yaml says
    nothing else; where it says ``saturates``, the crank stays below it by more than 1 % (the
    virtual rig's clamped duty, PLANT.md) and the twin flaps at the rig's frequency (measured
    drive: one twin sample per rig sample, at its crank angle)."""
    name, spec, bag = ref
    f_cmd, f_rig = spec['frequency_hz'], bag.reached_hz()
    if spec.get('saturates'):
        assert f_rig < 0.99 * f_cmd, f'{name}: reached {f_rig:.3f} Hz'
    else:
        assert f_rig == pytest.approx(f_cmd, rel=0.01), f'{name}: reached {f_rig:.3f} Hz'
    since = bag.flapping_since_s()
    t = bag.stamps(full(SIM_MOTOR_CURRENTS))
    ph = np.array([m.flap_phase_rad for _, m in bag.msgs[full(SIM_MOTOR_CURRENTS)]])
    sel = (t > since) & np.isfinite(ph)
    f_twin = float(np.polyfit(t[sel], np.unwrap(ph[sel]) / (2 * np.pi), 1)[0])
    assert f_twin == pytest.approx(f_rig, rel=1e-3)


@pytest.mark.parametrize('stroke', ['upstroke', 'downstroke'])
def test_rig_raw_currents_swing_as_the_twins(ref, stroke) -> None:
    """The raw (unfiltered) currents after the start-up: the rig's swing is the twin's within the
    amplitude band (the rig's plant loads its crank with the twin's wing model), its mean within
    what the rig's own motor and sensor truth adds, and it never leaves the sensor's
    range (an independent check of the recorded samples, not the live analysis)."""
    _, _, bag = ref
    since = bag.flapping_since_s()
    swing = {}
    for source, topic in (('rig', full(MOTOR_CURRENTS)),
                          ('twin', full(SIM_MOTOR_CURRENTS))):
        t = bag.stamps(topic)
        x = np.array([getattr(m, f'{stroke}_raw_a') for _, m in bag.msgs[topic]])[t > since]
        assert len(x) > 1000, f'{source}: too few samples after the start-up'
        lo, hi = np.percentile(x, [1.0, 99.0])   # robust to the rig's sensor noise
        swing[source] = (hi - lo, float(np.mean(x)))
    lo_band, hi_band = SPEC['amplitude_ratio_band']
    ratio = swing['rig'][0] / swing['twin'][0]
    assert lo_band <= ratio <= hi_band, f'{stroke}: raw swing ratio {ratio:.3f}'
    # the means: the rig's truth (plant.yaml) is not the twin's Table I motor: a +0.06 A
    # upstroke sensor zero (-0.04 A downstroke), 0.02 A more no-load current per motor, ~0.02 A
    # of gearbox Coulomb friction, and efficiency 0.55 / K_t 2.45e-3 / stroke share 0.64
    # against 0.6 / 2.3e-3 / 0.6 (+5-10 % of the load current): 0.1-0.2 A together (measured
    # 0.17 A at 2.5 Hz, 0.21 A at 3.5 Hz on the upstroke, 2026-12-24); batwing-fit recovers them
    assert abs(swing['rig'][1] - swing['twin'][1]) < 0.25, f'{stroke}: means {swing}'
    assert swing['rig'][0] < 5.0        # A: the ACS712-5A's range


def _last_cycle_tip(bag: Bag, f0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tip y, z over the last full cycle of the twin, from one top reversal of q1 to the next."""
    js = bag.msgs[full(SIM_JOINT_STATES)]
    q1 = np.array([m.position[0] for _, m in js])
    t_js = bag.stamps(full(SIM_JOINT_STATES))
    tip = bag.msgs[full(SIM_TIP)]
    t_tip = bag.stamps(full(SIM_TIP))
    y = np.array([m.point.y for _, m in tip])
    z = np.array([m.point.z for _, m in tip])
    # top reversals: local maxima of q1 at least 0.8 period apart
    period = 1.0 / f0
    tops = [i for i in range(1, len(q1) - 1) if q1[i] >= q1[i - 1] and q1[i] > q1[i + 1]]
    tops = [i for k, i in enumerate(tops) if k == 0 or t_js[i] - t_js[tops[k - 1]] > 0.8 * period]
    assert len(tops) >= 3, 'fewer than two full cycles of the twin'
    t0, t1 = t_js[tops[-2]], t_js[tops[-1]]
    sel = (t_tip >= t0) & (t_tip < t1)
    q1_tip = np.interp(t_tip[sel], t_js, q1)
    return y[sel], z[sel], q1_tip


def test_tip_path_is_an_eight_only_above_the_minimum_frequency(ref) -> None:
    name, spec, bag = ref
    if spec['figure_eight'] is None:
        pytest.skip(f'{name}: the shape is not asserted at {spec["frequency_hz"]} Hz')
    y, z, q1 = _last_cycle_tip(bag, bag.reached_hz())
    assert len(y) > 50
    # crossings within 3 % of the stroke ends are the turn-arounds themselves, not an 8;
    # crossings closer together than 1 % of the path's size are one touch (sampling)
    ang = np.arctan2(z, y)
    lo, hi = ang.min(), ang.max()
    margin = 0.03 * (hi - lo)
    size = float(np.hypot(np.ptp(y), np.ptp(z)))
    inner: list[tuple[float, float]] = []
    for py, pz in polyline_self_intersections(y, z):
        if lo + margin < np.arctan2(pz, py) < hi - margin and \
                all(np.hypot(py - a, pz - b) > 0.01 * size for a, b in inner):
            inner.append((py, pz))
    if spec['figure_eight']:
        assert inner, f'{name}: the tip path does not cross itself (no 8)'
    else:
        assert not inner, f'{name}: the tip path crosses itself at {inner}'
    # the twin's own detector (strokes' spans compared at equal shoulder angles) agrees
    q1d = np.gradient(q1)
    assert (figure_eight_crossings(q1, q1d, y, z) > 0) == bool(inner)
