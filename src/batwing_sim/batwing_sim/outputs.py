"""The layout of the model's output vector, ``_generated.outputs(q, qd, s, P)``: one table.

:data:`FIELDS` is the one home of the layout: :func:`batwing_sim.derivation.generate` writes the
outputs in this order (and fails if a field's size differs), and every reader indexes the
vector through the names below instead of numbers of its own: slices for the vectors, ints for
the scalars (plain module-level ints, so the numba kernels of :mod:`batwing_sim.fast` use them as
compile-time constants). :func:`unpack` gives them all by name.
"""

from __future__ import annotations

from typing import Any, NamedTuple

#: (name, size, meaning) in vector order
FIELDS: tuple[tuple[str, int, str], ...] = (
    ('aero_force', 3, 'f_aero, aerodynamic force, base frame [N]'),
    ('f_nw', 1, 'wing-normal aerodynamic force (lift_n, >= 0) [N]'),
    ('f_tw', 1, 'wing-tangential aerodynamic force (drag_n = -f_tw) [N]'),
    ('center_of_pressure', 3, 'rp, centre of pressure, base frame [m]'),
    ('tip', 3, 'hand tip, base frame [m]'),
    ('tip_wing', 3, 'r_tw, hand tip, wing frame [m]'),
    ('tension_per_chord', 1, 'membrane tension per metre of chord k_w (l_k - l0) [N/m]'),
    ('kinetic_energy', 1, 'kinetic energy [J]'),
    ('potential_energy', 1, 'potential energy of gravity [J]'),
)


def _layout() -> dict[str, Any]:
    out: dict[str, Any] = {}
    i = 0
    for name, size, _ in FIELDS:
        out[name] = i if size == 1 else slice(i, i + size)
        i += size
    out['SIZE'] = i
    return out


_AT = _layout()
SIZE: int = _AT['SIZE']
AERO_FORCE: slice = _AT['aero_force']
AERO_FORCE_Z: int = AERO_FORCE.start + 2        # the vertical component (base z)
F_NW: int = _AT['f_nw']
F_TW: int = _AT['f_tw']
CENTER_OF_PRESSURE: slice = _AT['center_of_pressure']
TIP: slice = _AT['tip']
TIP_WING: slice = _AT['tip_wing']
TIP_WING_X: int = TIP_WING.start                # chordwise
TIP_WING_Y: int = TIP_WING.start + 1            # spanwise: the wing's span b
TENSION_PER_CHORD: int = _AT['tension_per_chord']
KINETIC_ENERGY: int = _AT['kinetic_energy']
POTENTIAL_ENERGY: int = _AT['potential_energy']


class Outputs(NamedTuple):
    """The output vector by name (arrays where the inputs were arrays)."""

    aero_force: Any
    lift_n: Any                 # f_nw
    drag_n: Any                 # -f_tw
    center_of_pressure: Any
    tip: Any
    tip_wing: Any
    tension_per_chord: Any
    kinetic_energy_j: Any
    potential_energy_j: Any


def unpack(o: Any) -> Outputs:
    """Name the entries of one output vector ``o`` (a tuple or array of length SIZE)."""
    if len(o) != SIZE:
        raise ValueError(f'model output vector of length {len(o)}, expected {SIZE}')
    return Outputs(o[AERO_FORCE], o[F_NW], -o[F_TW], o[CENTER_OF_PRESSURE], o[TIP],
                   o[TIP_WING], o[TENSION_PER_CHORD], o[KINETIC_ENERGY], o[POTENTIAL_ENERGY])
