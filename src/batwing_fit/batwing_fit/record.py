"""What a fit reads: the rig's currents, its flap commands and its status (ROS-free).

:func:`read_rig_bag` takes exactly what a real rig's bag holds (``/batwing/motor_currents``,
``/batwing/flap_command``, ``/batwing/rig_status``; nothing of the twin, nothing of the
virtual rig's truth) through batwing_analysis.bagio's reader and type store.
:func:`simulate` makes the same record straight from the virtual rig's plant library (no
processes, no DDS), for unit tests and the benchmark.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
import sys
from typing import Any, Sequence

import numpy as np

from batwing_analysis.bagio import CURRENT_TOPICS, FLAP_COMMAND_TOPIC, RIG_STATUS_TOPIC
from batwing_analysis.errors import BagError
from batwing_common import limits, topics
from batwing_common.stamps import stamp_s

CURRENTS_TOPIC = CURRENT_TOPICS['rig']
COMMAND_TOPIC = FLAP_COMMAND_TOPIC
STATUS_TOPIC = RIG_STATUS_TOPIC
DIAGNOSTICS_TOPIC = topics.DIAGNOSTICS
#: /diagnostics keys (any status) read as the rig's wing events, by the event they count
RIG_EVENT_KEYS = {'wing_resets': ('wing_resets', 'plant_wing_resets'),
                  'wing_domain_exits': ('wing_domain_exits', 'plant_wing_domain_exits',
                                        'domain_exits')}


class FitInputError(ValueError):
    """A record the fit cannot use (one line naming why)."""


@dataclass(frozen=True)
class Command:
    """One flap command as the rig received it."""

    t_s: float
    enable: bool
    frequency_hz: float
    ramp_s: float


@dataclass
class RigRecord:
    """The rig's side of a run: currents [A] at their stamps [s], crank phase, commands."""

    t_s: np.ndarray
    up_a: np.ndarray
    down_a: np.ndarray
    phase_rad: np.ndarray                  # the rig's crank phase, NaN where not sensed
    commands: list[Command]
    duty: np.ndarray = field(default_factory=lambda: np.zeros(0))   # per sample, [-1, 1]
    status_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    status_enabled: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    source: str = ''
    #: what the rig says about its own wing, where it says it: 'wing_resets' (numerical
    #: blow-ups) and 'wing_domain_exits' (left the model's valid fold range); from a bag's
    #: /diagnostics (the largest count any status reported) or from simulate's plant
    rig_events: dict = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size > 1 else 0.0


def read_rig_bag(path: str | Path) -> RigRecord:
    """The rig record of a bag (BagError subclasses: missing, truncated, lacking topics)."""
    from batwing_analysis import bagio
    rows: dict[str, list[Any]] = {CURRENTS_TOPIC: [], COMMAND_TOPIC: [], STATUS_TOPIC: [],
                                  DIAGNOSTICS_TOPIC: []}
    with bagio.BagFile(path) as reader:     # the bag's own definitions first
        bag = reader.path
        reader.check_types()
        reader.require((CURRENTS_TOPIC, COMMAND_TOPIC))
        for topic, log_ns, _, msg in reader.messages(rows):
            rows[topic].append((log_ns * 1e-9, msg))
    cur = rows[CURRENTS_TOPIC]
    if not cur:
        raise FitInputError(f"bag '{bag}': no messages on {CURRENTS_TOPIC}")
    t = np.array([stamp_s(m.header.stamp) for _, m in cur])
    # duplicates dropped, a log-order shuffle sorted, stamps against the sequence numbers
    # refused (StampOrderError, a BagError): one line each (issue #24 section 4)
    order, notes = bagio.order_samples(t, np.array([m.seq for _, m in cur], dtype=np.int64),
                                       f'rig ({CURRENTS_TOPIC})')
    for note in notes:
        print(f'batwing-fit: warning: {note}', file=sys.stderr)
    rec = RigRecord(
        t_s=t[order],
        up_a=np.array([m.upstroke_raw_a for _, m in cur])[order],
        down_a=np.array([m.downstroke_raw_a for _, m in cur])[order],
        phase_rad=np.array([m.flap_phase_rad for _, m in cur], dtype=float)[order],
        commands=[],
        duty=np.array([m.motor_duty for _, m in cur], dtype=float)[order],
        source=str(bag))
    for ts, m in rows[COMMAND_TOPIC]:
        stamp = stamp_s(m.header.stamp)
        rec.commands.append(Command(stamp if stamp > 0.0 else ts, bool(m.enable),
                                    float(m.frequency_hz), float(m.ramp_s)))
    rec.commands.sort(key=lambda c: c.t_s)
    st = rows[STATUS_TOPIC]
    if st:
        rec.status_t_s = np.array([stamp_s(m.header.stamp) for _, m in st])
        rec.status_enabled = np.array([bool(m.motors_enabled) for _, m in st])
    rec.rig_events = _rig_events(m for _, m in rows[DIAGNOSTICS_TOPIC])
    return rec


def _rig_events(diagnostics: Any) -> dict:
    """The largest wing-event counts the rig's /diagnostics reported (names: RIG_EVENT_KEYS;
    nothing where the rig reports none)."""
    out: dict[str, int] = {}
    for arr in diagnostics:
        for st in getattr(arr, 'status', ()):
            if 'sim_node' in st.name:     # the twin's own counters are not the rig's
                continue
            for kv in st.values:
                for event, keys in RIG_EVENT_KEYS.items():
                    if kv.key in keys:
                        try:
                            n = int(float(kv.value))
                        except ValueError:
                            continue
                        out[event] = max(out.get(event, 0), n)
    return out


def staircase(frequencies_hz: Sequence[float], dwell_s: float | Sequence[float],
              rest_s: float = 2.0, ramp_s: float = 0.5, first_ramp_s: float = 1.0,
              stop_ramp_s: float = 1.0) -> tuple[list[Command], float]:
    """Commands of a frequency staircase (as the identification profile) and its length."""
    dwells = [dwell_s] * len(frequencies_hz) if isinstance(dwell_s, (int, float)) \
        else list(dwell_s)
    t = rest_s
    out = []
    for i, (f, d) in enumerate(zip(frequencies_hz, dwells)):
        out.append(Command(t, True, float(f), first_ramp_s if i == 0 else ramp_s))
        t += d
    out.append(Command(t, False, 0.0, stop_ramp_s))
    return out, t + stop_ramp_s + 1.0


def profile_commands(path: str | Path, tail_s: float = 2.0) -> tuple[list[Command], float]:
    """The flap commands of a flap_profile parameter file (batwing-run --profile NAME: the
    ``/**/flap_profile`` section, as flap_profile sends them from its start) and the record's
    length (the stop ramp plus ``tail_s`` of motors-off samples)."""
    import yaml

    from batwing_common.params_file import node_parameters
    p = node_parameters(yaml.safe_load(Path(path).read_text()), 'flap_profile')
    cmds = [Command(float(t), True, float(f), float(r))
            for t, f, r in zip(p['t_s'], p['frequency_hz'], p['ramp_s'])]
    stop = float(p['stop_after_s'])
    cmds.append(Command(stop, False, 0.0, float(p['stop_ramp_s'])))
    return cmds, stop + float(p['stop_ramp_s']) + tail_s


def simulate(commands: Sequence[Command], duration_s: float, plant_sets: Sequence[str] = (),
             seed: int = 1, rate_hz: float = 500.0, max_duty: float = 0.95,
             a_per_count: float = limits.CURRENT_A_PER_COUNT,
             offset_counts: float = limits.CURRENT_OFFSET_COUNTS
             ) -> RigRecord:
    """The record the driver would publish from the virtual rig (plant library, no I/O).

    The crank set-point follows the flap schedule (the firmware's ramp semantics); currents
    are the ADC counts the plant's sensors give, converted as driver_node converts them
    (nominal offset and gain: the sensor's own errors stay in), the phase is the plant's.
    """
    from batwing_rig import truth
    from batwing_rig.plant import RigPlant
    from batwing_sim.schedule import FlapSchedule

    plant = RigPlant(config=truth.load_plant(sets=plant_sets, seed=seed))
    sched = FlapSchedule(max_frequency_hz=10.0)
    pending = sorted(commands, key=lambda c: c.t_s)
    n = int(math.floor(duration_s * rate_hz))
    t_s = np.arange(1, n + 1) / rate_hz
    up = np.empty(n)
    down = np.empty(n)
    phase = np.empty(n)
    duty = np.empty(n)
    k = 0
    st_t, st_en = [], []
    for i, t in enumerate(t_s):
        while k < len(pending) and pending[k].t_s <= t:
            c = pending[k]
            sched.command(c.enable, c.frequency_hz, c.ramp_s, c.t_s)
            k += 1
        enabled = sched.running(t)      # the firmware disarms at the end of a stop ramp
        out = plant.step_to(t, sched.frequency(t), 0.0, enabled, max_duty)
        up[i] = (out.adc_up - offset_counts) * a_per_count
        down[i] = (out.adc_down - offset_counts) * a_per_count
        phase[i] = out.phase_rad if enabled else math.nan
        duty[i] = round(out.duty, 3)
        if i % int(rate_hz / 10) == 0:
            st_t.append(t)
            st_en.append(enabled)
    events = {}
    if plant.wing is not None:
        events = {'wing_resets': int(plant.wing.resets),
                  'wing_domain_exits': int(getattr(plant.wing, 'domain_exits', 0))}
    return RigRecord(t_s, up, down, phase, list(pending), duty, np.array(st_t),
                     np.array(st_en, dtype=bool), source='simulate', rig_events=events)


__all__ = ['BagError', 'Command', 'FitInputError', 'RigRecord', 'profile_commands', 'read_rig_bag',
           'simulate', 'staircase']
