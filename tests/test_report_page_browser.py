"""report/index.html opened in headless Chromium (Debian's chromium, over the DevTools Protocol):
the report of bags/ref_high (rig and twin from the whole graph; the 3.5 Hz step the virtual rig
does not reach) as batwing-analyze and then batwing-run write it (summary.json from the bag as
the job builds it), with a fit.json of the bag beside it. Checked: no console error, every
plot drawn with its data's point count (and the zoomed range re-decimated from the finer copy),
every figure decoded, every number on the page equal to analysis.json's, summary.json's and
fit.json's; a failed run's page starting with its problem. The screenshot is kept in
$BATWING_TEST_ARTIFACTS (default log/test-artifacts/report_page.png)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from batwing_testing import ROOT
from headless_chromium import Browser, chromium_path

BAG = ROOT / 'bags' / 'ref_high'
ARTIFACTS = Path(os.environ.get('BATWING_TEST_ARTIFACTS', ROOT / 'log' / 'test-artifacts'))

if chromium_path() is None:
    if os.environ.get('CI'):
        pytest.fail('no chromium: scripts/bootstrap.sh --clients installs it',
                    pytrace=False)
    pytest.skip('no chromium (scripts/bootstrap.sh --clients installs it)',
                allow_module_level=True)

COLLECT = r"""JSON.stringify({
  h1: document.querySelector('h1').textContent,
  nums: Array.from(document.querySelectorAll('.num')).map(e => [e.dataset.src, e.dataset.path,
        parseFloat(e.dataset.scale || '1'), e.textContent]),
  plots: Array.from(document.querySelectorAll('.plot')).map(d => ({id: d.id,
        traces: Array.from(d.querySelectorAll('.scatterlayer .trace')).map(tr => {
          const l = tr.querySelector('path.js-line');
          return {line: l ? (l.getAttribute('d').match(/[ML]/g) || []).length : 0,
                  points: tr.querySelectorAll('path.point').length};})})),
  images: Array.from(document.images).map(i => [i.getAttribute('src'), i.complete,
        i.naturalWidth, i.naturalHeight]),
})"""


def lookup(doc, path):
    for k in json.loads(path):
        doc = doc[k] if isinstance(doc, list) else (doc or {}).get(k)
    return doc


def shown_equals(text, value, scale):
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return text == 'n/a'
    if isinstance(value, bool):
        return text == ('yes' if value else 'no')
    if isinstance(value, (int, float)):
        return math.isclose(float(text), value * scale, rel_tol=5e-4, abs_tol=1e-12)
    return text == str(value)


@pytest.fixture(scope='module')
def report(tmp_path_factory):
    from batwing_analysis import offline
    from batwing_bringup.graph import bag_summary
    from batwing_bringup.job_report import frequency_steps, report_page
    out = tmp_path_factory.mktemp('run') / 'report'
    assert offline.main([str(BAG), '--out', str(out)]) == 0
    fit = {'bag': str(BAG.resolve()), 'parameters': {
        'c_v_n_m_s': {'value': 2.7e-3, 'ci95': [2.52e-3, 2.88e-3], 'nominal': 2.0e-3},
        'motor.efficiency': {'value': 0.556, 'ci95': [0.548, 0.564], 'nominal': 0.6},
        'time_offset_s': {'value': 1.0e-3, 'ci95': [0.8e-3, 1.2e-3], 'nominal': 0.0}},
        'residual_rms_a': {'nominal': 0.1188, 'fitted': 0.0103}}
    (out / 'fit.json').write_text(json.dumps(fit))
    doc = {'run_dir': str(out.parent), 'duration_s': 8.0, 'ran_s': 8.01, 'stop_s': 1.21,
           'port': '', 'domain_id': 22, 'stopped_by': '', 'notes': [],
           'nodes': [{'name': n, 'returncode': 0, 'killed': False,
                      'log': f'{out.parent}/logs/{n}.log'}
                     for n in ('recorder_node', 'driver_node', 'sim_node', 'analysis_node',
                               'flap_profile')],
           'bag': bag_summary(BAG), 'report': str(out), 'report_status': 0}
    frequency_steps(out / 'analysis.json', doc)
    doc['problems'], doc['status'] = [], 'complete'
    (out / 'summary.json').write_text(json.dumps(doc, indent=1))
    assert report_page(out, doc) == []
    return out, doc, fit


@pytest.mark.slow
def test_report_page_in_chromium(report, tmp_path):
    out, summary, fit = report
    analysis = json.loads((out / 'analysis.json').read_text())
    plots = json.loads((out / 'plots.json').read_text())
    page = out / 'index.html'
    with Browser(width=1280, height=900) as b:
        load_s = b.open(page)
        ready_s = b.wait_for('window.batwingReady === true')
        got = json.loads(b.evaluate(COLLECT))
        assert b.errors == []
        # the verdict: complete (the 3.5 Hz shortfall is a note, not a problem)
        assert got['h1'] == 'Complete: the run went well'
        # every plot drawn with its data's point count
        by_id = {p['id']: p['traces'] for p in got['plots']}
        for motor, srcs in plots['timeseries'].items():
            drawn = [t['line'] for t in by_id[f'ts-{motor}']]
            assert drawn == [s['display_n'] for s in srcs.values()], motor
            for src, s in srcs.items():
                assert s['samples'] == analysis['sources'][src]['samples']
                assert s['detail_n'] == s['samples']        # 8 s: all of it kept for zooming
                assert s['display_n'] <= plots['display_points']
                assert math.isclose(
                    s['max'], max(analysis['signals'][f'{src}/{motor}']['maps'][motor]
                                  ['peaks']['value']), rel_tol=0.05)
        for what, srcs in plots['return_maps'].items():
            drawn = [t['points'] for t in by_id[f'map-{what}']]
            want = [len(analysis['signals'][f'{src}/{what}']['maps'][m['stroke']]['peaks']
                        ['value']) - 1 for src, m in srcs.items()]
            assert drawn == want and min(want) > 10, what
        assert set(by_id) == {f'ts-{m}' for m in plots['timeseries']} | {
            f'map-{w}' for w in plots['return_maps']}
        # every figure decoded
        imgs = {src: (ok, w, h) for src, ok, w, h in got['images']}
        assert set(imgs) == set(analysis['figures']) and len(imgs) >= 6
        assert all(ok and w > 0 and h > 0 for ok, w, h in imgs.values()), imgs
        # every number the JSON's
        docs = {'analysis': analysis, 'summary': summary, 'fit': fit}
        for src, path, scale, text in got['nums']:
            assert shown_equals(text, lookup(docs[src], path), scale), (src, path, text)
        paths = {(src, json.loads(path)[0]) for src, path, *_ in got['nums']}
        assert {('analysis', 'frequency_steps'), ('analysis', 'step_comparison'),
                ('analysis', 'comparison'), ('summary', 'bag'), ('summary', 'nodes'),
                ('fit', 'parameters')} <= paths
        assert analysis['frequency_steps'][0]['reached'] is False      # the saturated step
        # zoom: the range re-decimated from the finer copy (here: every sample in it)
        b.evaluate("Plotly.relayout(document.getElementById('ts-upstroke'), "
                   "{'xaxis.range': [2.0, 3.0]}).then(() => true)", await_promise=True)
        b.wait_for('window.batwingZoomed')
        zoomed = json.loads(b.evaluate(COLLECT))
        from batwing_analysis.html_report import _unb64
        for motor, srcs in plots['timeseries'].items():
            want = [int(np.count_nonzero((_unb64(s['detail_t']) >= 2.0)
                                         & (_unb64(s['detail_t']) <= 3.0)))
                    for s in srcs.values()]
            drawn = [t['line'] for p in zoomed['plots'] if p['id'] == f'ts-{motor}'
                     for t in p['traces']]
            assert drawn == want and min(want) > 400, motor
        b.evaluate("Plotly.relayout(document.getElementById('ts-upstroke'), "
                   "{'xaxis.autorange': true}).then(() => true)", await_promise=True)
        b.wait_for('window.batwingZoomed === null')
        b.evaluate('window.scrollTo(0, 0)')
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shot = b.screenshot(ARTIFACTS / 'report_page.png')
        assert b.errors == []
        # a failed run: the page's first line says what went wrong
        failed = tmp_path / 'failed'
        from batwing_analysis.html_report import write_page
        problem = 'rig link never came up on /dev/ttyNOPE (driver link state CONNECTING)'
        write_page(failed, {**summary, 'problems': [problem], 'status': 'with problems',
                            'bag': None})
        b.open(failed / 'index.html')
        assert b.evaluate("document.querySelector('h1').textContent") == f'Problem: {problem}'
        assert b.errors == []
    print(f'\nreport page {page.stat().st_size / 1e6:.2f} MB, load {load_s:.2f} s, plots ready '
          f'{ready_s:.2f} s after it; screenshot {shot}')
