"""The model's output vector has one layout (batwing_sim.outputs.FIELDS): the generated code
writes it in that order (test_sim_jacobians checks the generated file is what the derivation
writes from the table) and every reader takes its entries by name."""

from __future__ import annotations

from pathlib import Path
import re

import numpy as np
import pytest

from batwing_sim import _generated as gen
from batwing_sim import fast, model
from batwing_sim import outputs as ov
from batwing_sim.params import load_params

PKG = Path(__file__).resolve().parents[1] / 'batwing_sim'


def test_the_table_covers_the_generated_vector_without_gaps() -> None:
    p = load_params()
    o = gen.outputs(0.1, 0.2, 0.3, 0.4, 1.0, 0.5, 0.2, 0.1, 1.0, p.vector())
    assert len(o) == ov.SIZE == sum(size for _, size, _ in ov.FIELDS)
    covered = sorted(i for name, size, _ in ov.FIELDS
                     for i in np.atleast_1d(np.arange(ov.SIZE)[getattr(ov, name.upper())]))
    assert covered == list(range(ov.SIZE))
    with pytest.raises(ValueError, match='length 16, expected 17'):
        ov.unpack(o[:-1])


def test_model_solve_and_the_fast_kernel_read_the_same_entries() -> None:
    p = load_params()
    q, qd = np.array([0.2, 0.4, 0.3, 0.1]), np.array([1.5, -0.3, 0.2, 0.05])
    sol = model.solve(p, q, qd, (q[0], qd[0], 0.7))
    *_, o = fast.solve_full(q, qd, 0.7, 1.0, p.vector())
    named = ov.unpack(o)
    np.testing.assert_allclose(sol.aero_force, named.aero_force, rtol=1e-12)
    np.testing.assert_allclose(sol.tip, named.tip, rtol=1e-12)
    np.testing.assert_allclose(sol.tip_wing, named.tip_wing, rtol=1e-12)
    assert sol.lift_n == pytest.approx(named.lift_n, rel=1e-12) and sol.lift_n >= 0.0
    assert sol.drag_n == pytest.approx(named.drag_n, rel=1e-12)
    assert sol.kinetic_energy_j == pytest.approx(named.kinetic_energy_j, rel=1e-12)
    # the kinetic energy is 1/2 qd^T M_bar qd (an independent reading of that entry)
    M, _, _, _ = model.mass_and_rhs(p, q, qd)
    assert named.kinetic_energy_j == pytest.approx(0.5 * qd @ M @ qd, rel=1e-9)


def test_no_module_indexes_the_output_vector_by_number() -> None:
    """``outputs(...)[8:11]`` or ``o[14]`` outside the table is a second home of the layout."""
    bad = re.compile(r'outputs\([^()]*\)\s*\[\s*\d|\bo\[\s*\d+\s*[]:]')
    found = [f'{f.name}:{n}: {line.strip()}' for f in sorted(PKG.glob('*.py'))
             if f.name not in ('_generated.py', 'outputs.py')
             for n, line in enumerate(f.read_text().splitlines(), 1) if bad.search(line)]
    assert not found, found
