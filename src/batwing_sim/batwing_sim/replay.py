"""The measured-drive twin recomputed offline: sim_node's ``_on_rig`` without a node.

:class:`ReplayConfig` holds what the measured twin's output depends on: the wing parameters
(``params_file`` or Table I, ``joint_damping_n_m_s`` >= 0 replacing c_v) and ``dt_s``,
``bridge_max_s``, ``crank_window``, ``crank_window_s``, ``rig_phase_offset_rad``, ``frame_id``,
``publish_wing_state``; built from a sim_node parameter set (as a bag records it) or from
config/sim.yaml over the ParamSpec defaults. :func:`replay` runs the rig samples, in order,
through :class:`batwing_sim.crank.MeasuredTwin` as sim_node does (the phase offset added mod 2
pi; given the live twin's :class:`~batwing_sim.live_record.LiveRecord`, its late orbit searches
at its cycles), and :class:`TwinCdr` gives the five messages' CDR bytes as sim_node publishes
them (:class:`batwing_sim.conversions.SampleCdr`). No clock is read: the same rig samples give
the same bytes. The bag side (reading, pairing, comparing, writing) is in
``batwing_analysis.replay`` and ``batwing-twin-replay`` (batwing_bringup).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

from batwing_common import topics as names
from batwing_sim.crank import measured_twin, MeasuredCounters, MeasuredTwin, RigSample
from batwing_sim.live_record import LiveRecord
from batwing_sim.params import ParamsError, WingParams, load_params
from batwing_sim.twin import TwinSample

TWO_PI = 2.0 * math.pi
#: the twin's topics as a bag records them (sim_node's relative names in /batwing), in
#: SampleCdr's order
TWIN_TOPICS = (
    (names.full(names.SIM_JOINT_STATES), 'sensor_msgs/msg/JointState'),
    (names.full(names.SIM_AERO_WRENCH), 'geometry_msgs/msg/WrenchStamped'),
    (names.full(names.SIM_TIP), 'geometry_msgs/msg/PointStamped'),
    (names.full(names.SIM_MOTOR_CURRENTS), 'batwing_msgs/msg/MotorCurrents'),
    (names.full(names.SIM_WING_STATE), 'batwing_msgs/msg/WingState'),
)
#: the sim_node parameters the measured twin's output depends on
USED = ('params_file', 'joint_damping_n_m_s', 'dt_s', 'bridge_max_s', 'crank_window',
        'crank_window_s', 'rig_phase_offset_rad', 'frame_id', 'publish_wing_state', 'drive',
        'end_stops', 'orbit_follow')


class ReplayConfigError(ValueError):
    """A sim_node parameter set the replay cannot use (names the parameter and the value)."""


def sim_yaml_path() -> Path | None:
    """The installed config/sim.yaml (or the source tree's)."""
    from batwing_common.params_file import installed_config
    return installed_config('batwing_sim', 'sim.yaml', Path(__file__).resolve().parents[1])


def default_parameters() -> dict[str, Any]:
    """sim_node's parameters as config/sim.yaml sets them, over the ParamSpec defaults."""
    import yaml

    from batwing_common.params_file import node_parameters
    from batwing_sim.node_params import SPECS
    values = {s.name: s.default for s in SPECS}
    path = sim_yaml_path()
    if path is not None:
        values.update(node_parameters(yaml.safe_load(path.read_text()) or {}, 'sim_node'))
    return values


@dataclass(frozen=True)
class ReplayConfig:
    """What the measured twin's output depends on (module docstring)."""

    params: WingParams
    dt_s: float
    bridge_max_s: float
    crank_window: int
    crank_window_s: float
    rig_phase_offset_rad: float
    frame_id: str
    publish_wing_state: bool
    drive: str
    values: dict[str, Any]       # the parameters used (USED), for the record

    @classmethod
    def from_parameters(cls, given: Mapping[str, Any] | None) -> ReplayConfig:
        """From a sim_node parameter set (None or missing keys: :func:`default_parameters`);
        ReplayConfigError naming a parameter the replay cannot use."""
        values = default_parameters()
        if given is not None and 'orbit_follow' not in given:
            values['orbit_follow'] = False     # a twin from before the follower had none
        values.update({k: v for k, v in (given or {}).items() if k in USED})
        used = {k: values.get(k) for k in USED}
        try:
            pf = str(used['params_file'] or '')
            if pf and not Path(pf).is_file():
                raise ReplayConfigError(f"sim_node params_file '{pf}' not found (the wing "
                                        f"parameters the twin ran with)")
            params = load_params(pf or None)
            damping = float(used['joint_damping_n_m_s'])
            if damping >= 0.0:
                params = params.with_(c_v_n_m_s=damping)
            cfg = cls(params, float(used['dt_s']), float(used['bridge_max_s']),
                      int(used['crank_window']), float(used['crank_window_s']),
                      float(used['rig_phase_offset_rad']), str(used['frame_id']),
                      bool(used['publish_wing_state']), str(used['drive']), used)
            cfg.twin()       # the engine refuses what sim_node would refuse
        except ParamsError as exc:
            raise ReplayConfigError(f'sim_node wing parameters: {exc}') from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ReplayConfigError):
                raise
            raise ReplayConfigError(f'sim_node parameters {used}: {exc}') from None
        return cfg

    def twin(self) -> MeasuredTwin:
        """A fresh engine, built as SimNode.__init__ builds it."""
        return measured_twin(self.params, self.values)

    def topics(self) -> tuple[tuple[str, str], ...]:
        """The twin topics sim_node publishes with this configuration."""
        return TWIN_TOPICS if self.publish_wing_state else TWIN_TOPICS[:4]


class Replay:
    """Rig samples in, (rig sample, twin sample) out, as sim_node's ``_on_rig`` steps them;
    ``counters`` (MeasuredCounters) and ``engine`` as the run left them."""

    def __init__(self, cfg: ReplayConfig, live: LiveRecord | None = None) -> None:
        self.cfg = cfg
        self.engine = cfg.twin()
        if live is not None and self.engine.follower is not None:
            # the live twin's late orbit searches, taken at its cycles (batwing_sim.live_record)
            self.engine.follower.take_at = dict(live.late)
        self.events: list[str] = []      # the engine's gap, restart and divergence notes

    @property
    def counters(self) -> MeasuredCounters:
        return self.engine.n

    def step(self, rs: RigSample) -> TwinSample | None:
        """One rig sample (its phase as the rig reported it); the twin's sample or None."""
        phase = rs.phase_rad
        if math.isfinite(phase):
            phase = (phase + self.cfg.rig_phase_offset_rad) % TWO_PI
            rs = replace(rs, phase_rad=phase)
        before = self.engine.last_event
        sample = self.engine.step(rs)
        if self.engine.last_event != before:
            self.events.append(self.engine.last_event)
        return sample

    def run(self, samples: Iterable[RigSample]) -> Iterator[tuple[RigSample, TwinSample]]:
        for rs in samples:
            s = self.step(rs)
            if s is not None:
                yield rs, s


def replay(samples: Iterable[RigSample], cfg: ReplayConfig
           ) -> Iterator[tuple[RigSample, TwinSample]]:
    """The measured twin's samples for ``samples`` (module docstring)."""
    return Replay(cfg).run(samples)


class TwinCdr:
    """The CDR bytes sim_node publishes for a twin sample: one per topic of ``cfg.topics()``."""

    def __init__(self, cfg: ReplayConfig) -> None:
        from batwing_sim.conversions import SampleCdr
        self._cdr = SampleCdr(cfg.params.ratio_3, cfg.params.ratio_4, cfg.frame_id)
        self._n = len(cfg.topics())

    def __call__(self, sample: TwinSample, stamp_ns: int) -> tuple[bytes, ...]:
        return self._cdr.fill(sample, stamp_ns)[:self._n]


__all__ = ['ReplayConfig', 'ReplayConfigError', 'Replay', 'TWIN_TOPICS', 'TwinCdr',
           'default_parameters', 'replay']
