"""batwing-fit as a user runs it (python -m batwing_fit.cli): a bad or short bag is refused in
one line, exit 1, and nothing is written (the fit itself: src/batwing_fit/test/test_fit.py)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

from batwing_testing import ROOT


@pytest.mark.parametrize('bag, words', [
    ('/nonexistent/bag', ['/nonexistent/bag']),
    ('@refbag', ['too short']),          # a reference bag flaps at one frequency only
])
@pytest.mark.slow
def test_batwing_fit_refuses_a_bad_or_short_bag_in_one_line(bag, words, tmp_path):
    if bag == '@refbag':
        bag = str(ROOT / 'bags' / 'ref_mid')
        if not Path(bag, 'metadata.yaml').exists():
            pytest.skip('no reference bag in this tree')
    r = subprocess.run([sys.executable, '-m', 'batwing_fit.cli', bag, '--out',
                        str(tmp_path / 'out')], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    for w in words:
        assert w in last
    assert not (tmp_path / 'out' / 'fit.json').exists()
