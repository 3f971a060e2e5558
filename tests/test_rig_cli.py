"""batwing-fake-rig as a user runs it (python -m batwing_rig.server): a bad plant set is refused
with exit 2 and one line naming it, in each backend (the plant sets themselves:
src/batwing_rig/test/test_rig_truth.py)."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.parametrize('backend', [[], ['--firmware-in-the-loop']])
def test_batwing_fake_rig_refuses_a_bad_plant_set_with_exit_2_and_one_line(backend, tmp_path):
    r = subprocess.run([sys.executable, '-m', 'batwing_rig.server', *backend,
                        '--dir', str(tmp_path), '--plant-set', 'motor.nope=1'],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and 'motor.nope' in lines[0] and 'motor.efficiency' in lines[0]
