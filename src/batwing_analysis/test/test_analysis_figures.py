"""The figure registry (batwing_analysis.figures): a figure joins batwing-analyze's PNGs,
analysis.json's list and the report page in one place."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from batwing_analysis import figures, html_report
from batwing_analysis.figures import Figure
from batwing_analysis.offline import main
from batwing_analysis.synthetic import settling_currents, write_currents_bag


@pytest.fixture()
def registry(monkeypatch: pytest.MonkeyPatch) -> dict[str, Figure]:
    """The registry as it stands, restored after the test."""
    monkeypatch.setattr(figures, 'FIGURES', dict(figures.FIGURES))
    return figures.FIGURES


@pytest.fixture(scope='module')
def twin_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A twin-only bag: no rig to compare with, no phase (no section), no tip."""
    return write_currents_bag(tmp_path_factory.mktemp('bag') / 'run',
                              {'twin': settling_currents(4.0, seed=2, noise_a=0.0)})


@pytest.mark.slow
def test_a_figure_registered_in_one_place_is_drawn_listed_and_shown(registry, twin_bag,
                                                                    tmp_path):
    from batwing_common.figures import save_figure
    import matplotlib.pyplot as plt
    drawn = []

    @figures.figure('peak_counts', 'peak_counts.png', 'Peaks per signal')
    def _draw(result, path):
        counts = {n: s.primary_map.count for n, s in result.signals.items()}
        drawn.append(counts)
        fig, ax = plt.subplots(figsize=(3, 2))
        ax.bar(list(counts), list(counts.values()))
        save_figure(fig, path)

    out = tmp_path / 'out'
    assert main([str(twin_bag), '--out', str(out)]) == 0
    doc = json.loads((out / 'analysis.json').read_text())
    assert doc['figures'][-1] == 'peak_counts.png'
    assert (out / 'peak_counts.png').read_bytes()[:4] == b'\x89PNG'
    assert drawn == [{n: len(s['peaks']['value']) for n, s in doc['signals'].items()}]
    assert drawn[0]['twin/upstroke'] > 0
    page = (out / html_report.PAGE).read_text()
    assert 'src="peak_counts.png"' in page and 'Peaks per signal' in page


@pytest.mark.slow
def test_only_the_figures_that_apply_are_written(registry, twin_bag, tmp_path):
    figures.add(Figure('never', 'never.png', 'Never drawn', draw=_fail,
                       applies=lambda result: False))
    out = tmp_path / 'out'
    assert main([str(twin_bag), '--out', str(out)]) == 0
    doc = json.loads((out / 'analysis.json').read_text())
    # a twin alone: no section, no tip path, no rig to compare with
    assert doc['figures'] == ['lowpass_timeseries.png', 'settling.png', 'peak_envelope.png',
                              'return_map.png']
    assert not (out / 'never.png').exists()
    assert not {'section_map.png', 'tip_path.png', 'rig_vs_twin.png'} & \
        {p.name for p in out.iterdir()}


def _fail(result, path):
    raise AssertionError('a figure that does not apply was drawn')


def test_a_taken_name_or_file_is_refused(registry):
    with pytest.raises(ValueError, match="figure name 'return_map' is registered already"):
        figures.add(Figure('return_map', 'other.png', 'x', draw=_fail))
    with pytest.raises(ValueError, match="figure file 'settling.png' of 'mine' is written by "
                                         "'settling' already"):
        figures.add(Figure('mine', 'settling.png', 'x', draw=_fail))


def test_the_page_captions_come_from_the_registry_in_its_order():
    assert figures.captions() == [(f.filename, f.caption) for f in figures.FIGURES.values()]
    assert [f for f, _ in figures.captions()] == [
        'lowpass_timeseries.png', 'settling.png', 'peak_envelope.png', 'return_map.png',
        'section_map.png', 'tip_path.png', 'rig_vs_twin.png']
