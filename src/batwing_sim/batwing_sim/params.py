"""Wing, flapping and motor parameters: Table I of the seed paper as a frozen, validated value.

:func:`load_params` reads the YAML (default: the package's ``config/table1.yaml``), applies
overrides keyed like the YAML (``{'amplitude_deg': 0.0, 'motor.efficiency': 0.5}``), converts to
SI and validates. A bad value raises :class:`ParamsError` naming the field and the value.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
import math
import os
from typing import Any, Mapping

import numpy as np
import yaml



def _default_path() -> str:
    """config/table1.yaml of the package: in the source tree, else in share/batwing_sim."""
    here = os.path.dirname(os.path.realpath(__file__))
    candidates = [os.path.join(here, '..', 'config', 'table1.yaml')]
    prefix = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(here))))
    candidates.append(os.path.join(prefix, 'share', 'batwing_sim', 'config', 'table1.yaml'))
    for path in candidates:
        if os.path.exists(path):
            return os.path.normpath(path)
    return os.path.normpath(candidates[0])


DEFAULT_PATH = _default_path()


class ParamsError(ValueError):
    """A parameter value refused by :func:`load_params` (names the field and the value)."""

    def __init__(self, name: str, value: object, allowed: str) -> None:
        super().__init__(f"wing parameter '{name}': value {value!r} is not allowed; {allowed}")
        self.name = name
        self.value = value


@dataclass(frozen=True)
class MotorParams:
    """DC motor + gearbox of the rig (two motors driving one output in unison)."""

    gear_ratio: float = 58.0
    efficiency: float = 0.6
    torque_constant_n_m_per_a: float = 2.3e-3
    resistance_ohm: float = 1.4
    no_load_current_a: float = 0.15
    stroke_share: float = 0.6


@dataclass(frozen=True)
class WingParams:
    """All model parameters in SI units (angles in radians)."""

    m_a_kg: float
    m_f_kg: float
    m_h_kg: float
    l_a_m: float
    l_f_m: float
    l_h_m: float
    I_a_kg_m2: tuple[float, float, float]
    I_f_kg_m2: tuple[float, float, float]
    I_h_kg_m2: tuple[float, float, float]
    c_v_n_m_s: float
    ratio_3: float
    ratio_4: float
    q4_offset_rad: float
    c_r_m: float                 # effective root chord (printed value times chord_scale)
    c_t_m: float                 # effective tip chord
    x_lr_m: float
    x_lt_m: float
    l0_m: float
    k_n_per_m: float
    membrane_stiffness: str
    membrane: bool
    alpha_a_rad: float
    cd0: float
    e_w: float
    a0_per_rad: float
    rho_kg_m3: float
    v_inf_m_s: float
    aero: bool
    g_m_s2: float
    gyroscopic: bool
    amplitude_rad: float
    omega_rad_s: float
    q1_0_rad: float              # as printed in Table I
    q10_reading: str
    motor: MotorParams = field(default_factory=MotorParams)

    @property
    def q1_mean_rad(self) -> float:
        """Mean shoulder angle: q1 = -A cos(phase) + q1_mean (sign of q1_0 per q10_reading)."""
        return -self.q1_0_rad if self.q10_reading == 'printed' else self.q1_0_rad

    @property
    def frequency_hz(self) -> float:
        """Flapping frequency omega / 2 pi [Hz]."""
        return self.omega_rad_s / (2.0 * math.pi)

    @property
    def membrane_weight_n_per_m2(self) -> float:
        """Spring stiffness per metre of root chord used in the eq. 6 integral [N/m^2]."""
        if not self.membrane:
            return 0.0
        if self.membrane_stiffness == 'total':
            return self.k_n_per_m / self.c_r_m
        return self.k_n_per_m

    def with_(self, **changes: Any) -> WingParams:
        """A copy with some SI fields changed, validated."""
        out = replace(self, **changes)
        _validate(out)
        return out

    def vector(self) -> np.ndarray:
        """The flat float vector the generated code takes (order: :data:`VECTOR_FIELDS`)."""
        return param_vector(self)


#: order of the numeric parameter vector passed to the generated code
VECTOR_FIELDS = (
    'm_a', 'm_f', 'm_h', 'l_a', 'l_f', 'l_h',
    'Iax', 'Iay', 'Iaz', 'Ifx', 'Ify', 'Ifz', 'Ihx', 'Ihy', 'Ihz',
    'g', 'alpha', 'kw', 'l0', 'cr', 'ct', 'xlr', 'xlt',
    'rho', 'vinf', 'cd0', 'ew', 'a0', 'aero', 'gyro', 'cv', 'r3', 'r4', 'off4',
)


def param_vector(p: WingParams) -> np.ndarray:
    """Flatten the parameters for the generated numeric code."""
    return np.array([
        p.m_a_kg, p.m_f_kg, p.m_h_kg, p.l_a_m, p.l_f_m, p.l_h_m,
        *p.I_a_kg_m2, *p.I_f_kg_m2, *p.I_h_kg_m2,
        p.g_m_s2, p.alpha_a_rad, p.membrane_weight_n_per_m2, p.l0_m, p.c_r_m, p.c_t_m,
        p.x_lr_m, p.x_lt_m, p.rho_kg_m3, p.v_inf_m_s, p.cd0, p.e_w, p.a0_per_rad,
        1.0 if p.aero else 0.0, 1.0 if p.gyroscopic else 0.0, p.c_v_n_m_s,
        p.ratio_3, p.ratio_4, p.q4_offset_rad,
    ], dtype=float)


_POSITIVE = ('m_a_kg', 'm_f_kg', 'm_h_kg', 'l_a_m', 'l_f_m', 'l_h_m', 'c_r_m', 'c_t_m',
             'e_w', 'rho_kg_m3', 'g_m_s2', 'a0_per_rad', 'ratio_3', 'ratio_4')
_NON_NEGATIVE = ('c_v_n_m_s', 'l0_m', 'k_n_per_m', 'cd0', 'v_inf_m_s', 'amplitude_rad',
                 'omega_rad_s')
_CHOICES = {'membrane_stiffness': ('density', 'total'), 'q10_reading': ('printed', 'additive')}


def _validate(p: WingParams) -> None:
    for f in fields(p):
        value = getattr(p, f.name)
        if f.name in _CHOICES:
            if value not in _CHOICES[f.name]:
                raise ParamsError(f.name, value, f'one of {list(_CHOICES[f.name])}')
        elif isinstance(value, bool):
            continue
        elif isinstance(value, float):
            if not math.isfinite(value):
                raise ParamsError(f.name, value, 'must be finite')
        elif isinstance(value, tuple):
            if len(value) != 3 or not all(math.isfinite(v) and v > 0.0 for v in value):
                raise ParamsError(f.name, value, 'three finite positive principal inertias')
    for name in _POSITIVE:
        if not getattr(p, name) > 0.0:
            raise ParamsError(name, getattr(p, name), 'must be > 0')
    for name in _NON_NEGATIVE:
        if not getattr(p, name) >= 0.0:
            raise ParamsError(name, getattr(p, name), 'must be >= 0')
    if p.amplitude_rad > math.pi / 2:
        raise ParamsError('amplitude_rad', p.amplitude_rad, 'must be <= pi/2')
    if p.c_t_m > p.c_r_m:
        raise ParamsError('c_t_m', p.c_t_m, f'tip chord must not exceed the root chord {p.c_r_m}')
    if not 0.0 <= p.alpha_a_rad < math.pi / 4:
        raise ParamsError('alpha_a_rad', p.alpha_a_rad, 'must be in [0, pi/4) (small angle)')
    m = p.motor
    for name in ('gear_ratio', 'torque_constant_n_m_per_a', 'resistance_ohm'):
        if not (math.isfinite(getattr(m, name)) and getattr(m, name) > 0.0):
            raise ParamsError(f'motor.{name}', getattr(m, name), 'must be finite and > 0')
    if not (0.0 < m.efficiency <= 1.0):
        raise ParamsError('motor.efficiency', m.efficiency, 'must be in (0, 1]')
    if not (math.isfinite(m.no_load_current_a) and m.no_load_current_a >= 0.0):
        raise ParamsError('motor.no_load_current_a', m.no_load_current_a, 'must be >= 0')
    if not (0.0 <= m.stroke_share <= 1.0):
        raise ParamsError('motor.stroke_share', m.stroke_share, 'must be in [0, 1]')


def _as_float(raw: Mapping[str, Any], key: str) -> float:
    if key not in raw:
        raise ParamsError(key, None, 'missing from the parameter file')
    value = raw[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamsError(key, value, 'must be a number')
    return float(value)


def _as_bool(raw: Mapping[str, Any], key: str) -> bool:
    value = raw.get(key)
    if not isinstance(value, bool):
        raise ParamsError(key, value, 'must be true or false')
    return value


def _as_triple(raw: Mapping[str, Any], key: str) -> tuple[float, float, float]:
    value = raw.get(key)
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ParamsError(key, value, 'must be a list of three numbers')
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ParamsError(key, value, 'must be a list of three numbers') from None
    return out  # type: ignore[return-value]


def from_dict(raw: Mapping[str, Any]) -> WingParams:
    """Build and validate WingParams from a YAML-shaped mapping."""
    deg = math.pi / 180.0
    scale = _as_float(raw, 'chord_scale')
    if not scale > 0.0:
        raise ParamsError('chord_scale', scale, 'must be > 0')
    c_r = _as_float(raw, 'c_r_m') * scale
    c_t = _as_float(raw, 'c_t_m') * scale
    motor_raw = raw.get('motor', {})
    if not isinstance(motor_raw, Mapping):
        raise ParamsError('motor', motor_raw, 'must be a mapping')
    motor_kwargs = {}
    for f in fields(MotorParams):
        if f.name in motor_raw:
            motor_kwargs[f.name] = _as_float(motor_raw, f.name)
    unknown = set(motor_raw) - {f.name for f in fields(MotorParams)}
    if unknown:
        raise ParamsError('motor.' + sorted(unknown)[0], motor_raw[sorted(unknown)[0]],
                          'unknown motor parameter')
    p = WingParams(
        m_a_kg=_as_float(raw, 'm_a_kg'), m_f_kg=_as_float(raw, 'm_f_kg'),
        m_h_kg=_as_float(raw, 'm_h_kg'), l_a_m=_as_float(raw, 'l_a_m'),
        l_f_m=_as_float(raw, 'l_f_m'), l_h_m=_as_float(raw, 'l_h_m'),
        I_a_kg_m2=_as_triple(raw, 'I_a_kg_m2'), I_f_kg_m2=_as_triple(raw, 'I_f_kg_m2'),
        I_h_kg_m2=_as_triple(raw, 'I_h_kg_m2'), c_v_n_m_s=_as_float(raw, 'c_v_n_m_s'),
        ratio_3=_as_float(raw, 'ratio_3'), ratio_4=_as_float(raw, 'ratio_4'),
        q4_offset_rad=_as_float(raw, 'q4_offset_deg') * deg,
        c_r_m=c_r, c_t_m=c_t,
        x_lr_m=_as_float(raw, 'x_lr_fraction') * c_r,
        x_lt_m=_as_float(raw, 'x_lt_fraction') * c_t,
        l0_m=_as_float(raw, 'l0_m'), k_n_per_m=_as_float(raw, 'k_n_per_m'),
        membrane_stiffness=raw.get('membrane_stiffness'),
        membrane=_as_bool(raw, 'membrane'),
        alpha_a_rad=_as_float(raw, 'alpha_a_deg') * deg, cd0=_as_float(raw, 'cd0'),
        e_w=_as_float(raw, 'e_w'), a0_per_rad=_as_float(raw, 'a0_per_rad'),
        rho_kg_m3=_as_float(raw, 'rho_kg_m3'), v_inf_m_s=_as_float(raw, 'v_inf_m_s'),
        aero=_as_bool(raw, 'aero'), g_m_s2=_as_float(raw, 'g_m_s2'),
        gyroscopic=_as_bool(raw, 'gyroscopic'),
        amplitude_rad=_as_float(raw, 'amplitude_deg') * deg,
        omega_rad_s=_as_float(raw, 'omega_rad_s'), q1_0_rad=_as_float(raw, 'q1_0_deg') * deg,
        q10_reading=raw.get('q10_reading'),
        motor=MotorParams(**motor_kwargs),
    )
    _validate(p)
    return p


def load_raw(path: str | None = None) -> dict[str, Any]:
    """The YAML mapping (default file if ``path`` is None)."""
    path = DEFAULT_PATH if path is None else path
    try:
        with open(path, encoding='utf-8') as fh:
            raw = yaml.safe_load(fh)
    except OSError as exc:
        raise ParamsError('path', path, f'cannot be read ({exc.strerror})') from None
    except yaml.YAMLError as exc:
        raise ParamsError('path', path, f'is not valid YAML ({exc})') from None
    if not isinstance(raw, dict):
        raise ParamsError('path', path, 'must hold a mapping of parameters')
    return raw


def load_params(path: str | None = None,
                overrides: Mapping[str, Any] | None = None) -> WingParams:
    """Load Table I (or ``path``), apply ``overrides`` (YAML keys, 'motor.x' for motor keys)."""
    raw = load_raw(path)
    for key, value in (overrides or {}).items():
        if key.startswith('motor.'):
            motor = dict(raw.get('motor', {}))
            motor[key.split('.', 1)[1]] = value
            raw['motor'] = motor
        elif key in raw:
            raw[key] = value
        else:
            raise ParamsError(key, value, 'unknown parameter (not in the parameter file)')
    return from_dict(raw)


def as_dict(p: WingParams) -> dict[str, Any]:
    """Plain dict of the SI fields (for JSON reports)."""
    return asdict(p)
