"""report/index.html without a browser: the min-max decimation, the plot data, the page's numbers
against its JSON, the verdict of a failed run, the fit table (the page in Chromium:
tests/test_report_page_browser.py)."""

from __future__ import annotations

from html.parser import HTMLParser
import json
import math
from pathlib import Path

import numpy as np
import pytest

from batwing_analysis import html_report as hr
from batwing_common.topics import MOTOR_CURRENTS, full


class _Nums(HTMLParser):
    """The page's ``.num`` elements (source, path, scale, text) and its first h1."""

    def __init__(self) -> None:
        super().__init__()
        self.nums: list[tuple[str, str, float, str]] = []
        self.h1 = ''
        self._cur: list | None = None
        self._in_h1 = False

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if 'num' in (a.get('class') or '').split():
            self._cur = [a['data-src'], a['data-path'], float(a.get('data-scale', 1)), '']
        if tag == 'h1' and not self.h1:
            self._in_h1 = True

    def handle_endtag(self, tag):
        if tag == 'span' and self._cur is not None:
            self.nums.append(tuple(self._cur))
            self._cur = None
        if tag == 'h1':
            self._in_h1 = False

    def handle_data(self, data):
        if self._cur is not None:
            self._cur[3] += data
        if self._in_h1:
            self.h1 += data


def parse(page: str) -> _Nums:
    p = _Nums()
    p.feed(page)
    return p


def lookup(doc, path: str):
    """The value at a key path (None where the JSON has none: the page shows n/a)."""
    for k in json.loads(path):
        doc = doc[int(k)] if isinstance(doc, list) else (doc or {}).get(k)
    return doc


def shown_equals(text: str, value, scale: float) -> bool:
    """The page's text is the JSON's value (4 significant digits; n/a: null; yes/no: bool)."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return text == 'n/a'
    if isinstance(value, bool):
        return text == ('yes' if value else 'no')
    if isinstance(value, (int, float)):
        v = value * scale
        return math.isclose(float(text), v, rel_tol=5e-4, abs_tol=1e-12)
    return text == str(value)


def test_envelope_keeps_every_spike_and_the_count():
    rng = np.random.default_rng(1)
    n = 180_000                                   # six minutes at 500 Hz
    t = 100.0 + np.arange(n) / 500.0
    x = 0.3 + 0.01 * rng.standard_normal(n)
    spikes = rng.choice(n, 300, replace=False)
    x[spikes] = 1.0 + rng.random(300)             # one-sample peaks
    dips = rng.choice(np.setdiff1d(np.arange(n), spikes), 300, replace=False)
    x[dips] = -1.0 - rng.random(300)
    tt, xx = hr.minmax_envelope(t, x, 4000)
    assert tt.size <= 4000
    assert np.all(np.diff(tt) > 0)                # time order, real sample times
    for i in np.concatenate([spikes, dips]):      # two spikes in one bin: the larger stays
        same_bin = np.abs(t[spikes] - t[i]) < (t[-1] - t[0]) / 2000
        if i in spikes and same_bin.sum() == 1:
            assert t[i] in set(tt) and x[i] in set(xx)
    assert xx.max() == x.max() and xx.min() == x.min()
    short_t, short_x = hr.minmax_envelope(t[:3000], x[:3000], 4000)
    np.testing.assert_array_equal(short_x, x[:3000])      # small: the series itself


def test_envelope_skips_nan_and_keeps_each_bins_extremes():
    t = np.arange(10_000, dtype=float)
    x = np.sin(t / 37.0)
    x[500:700] = np.nan
    tt, xx = hr.minmax_envelope(t, x, 100)
    assert np.isfinite(xx).all() and tt.size <= 100
    edges = np.linspace(t[0], t[-1], 51)
    for a, b in zip(edges[:-1], edges[1:]):
        inside = (t >= a) & (t < b) & np.isfinite(x)
        if inside.any():
            got = xx[(tt >= a) & (tt < b)]
            assert np.nanmax(x[inside]) in got and np.nanmin(x[inside]) in got


def _series(seconds: float = 60.0):
    t = 50.0 + np.arange(int(seconds * 500)) / 500.0
    out = {}
    for k, (src, motor) in enumerate([(s, m) for s in hr.SOURCES for m in hr.MOTORS]):
        out[f'{src}/{motor}'] = {'t': t, 'filtered': np.sin(2 * np.pi * 2.5 * t + k) + 0.5}
    return out


def test_plots_doc_round_trips_and_decimates_a_whole_run():
    signals = {'rig/upstroke': {'unit': 'A', 'primary': 'upstroke', 'maps': {'upstroke': {
        'peaks': {'time_s': [51.0, 51.4, 51.8, 52.2], 'value': [1.0, 1.1, 1.05, 1.07]}}}}}
    doc = hr.plots_doc(_series(), signals)
    tr = doc['timeseries']['upstroke']['rig']
    assert tr['samples'] == 30_000 and tr['detail_n'] == 30_000
    assert tr['display_n'] <= hr.DISPLAY_POINTS
    x = hr._unb64(tr['display_x'])
    assert x.size == tr['display_n'] and math.isclose(x.max(), tr['max'], rel_tol=1e-6)
    assert hr._unb64(tr['detail_t'])[0] == 0.0            # times from the first sample
    m = doc['return_maps']['upstroke']['rig']
    assert m['n'] == 3 and m['x'] == [1.0, 1.1, 1.05] and m['y'] == [1.1, 1.05, 1.07]
    json.dumps(doc)


ANALYSIS = {
    'bag': '/nonexistent/bag', 'twin_source': 'recorded', 'missing_topics': [],
    'sources': {'rig': {'samples': 30000, 'duration_s': 60.0, 'sample_rate_hz_measured': 500.0,
                        'sequence_gaps': 0}},
    'topics': {full(MOTOR_CURRENTS): {'type': 'batwing_msgs/msg/MotorCurrents',
                                           'messages': 30000, 'rate_hz': 499.98}},
    'frequency_steps': [
        {'t_s': 0.0, 'end_s': 20.0, 'commanded_hz': 1.5, 'reached_hz': 1.5002,
         'reached_spread_hz': 0.001, 'twin_hz': 1.5, 'reached': True, 'settled_from_s': 2.0,
         'settled_to_s': 20.0},
        {'t_s': 20.0, 'end_s': 40.0, 'commanded_hz': 3.5, 'reached_hz': 3.381,
         'reached_spread_hz': None, 'twin_hz': 3.38, 'reached': False, 'settled_from_s': 22.0,
         'settled_to_s': 40.0}],
    'step_comparison': [
        {'motors': {'upstroke': {'cycles': 25, 'phase_lag_s': 0.0031, 'amplitude_ratio': 1.1,
                                 'rms_difference_a': 0.12, 'correlation': 0.99}},
         'settled': {'rig': True, 'twin': True}},
        {'motors': {'upstroke': {'cycles': 0, 'phase_lag_s': None, 'amplitude_ratio': None,
                                 'rms_difference_a': None, 'correlation': None}},
         'settled': {'rig': False, 'twin': True}}],
    'comparison': {'upstroke': {'cycles': 70, 'phase_lag_s_mean': 0.003,
                                'amplitude_ratio_mean': 1.12, 'rms_difference_a_mean': 0.1,
                                'correlation_mean': 0.98}},
    'figures': [],
}


def test_page_numbers_are_the_json_numbers(tmp_path):
    summary = {'run_dir': str(tmp_path), 'duration_s': 60.0, 'ran_s': 60.02, 'stop_s': 1.3,
               'port': '', 'domain_id': 22, 'stopped_by': '', 'notes': ['a note'],
               'problems': [], 'status': 'complete',
               'nodes': [{'name': 'driver_node', 'returncode': 0, 'killed': False,
                          'log': 'logs/driver_node.log'}],
               'bag': {'path': '/nonexistent/bag', 'duration_s': 61.2, 'message_count': 30009,
                       'size_bytes': 4_200_000, 'topics': {full(MOTOR_CURRENTS): {
                           'type': 'batwing_msgs/msg/MotorCurrents', 'count': 30000,
                           'rate_hz': 499.98}}}}
    page = hr.render(tmp_path, ANALYSIS, summary, hr.plots_doc(_series(2.0), {}),
                     plotly_js='/* plotly */')
    p = parse(page)
    assert p.h1 == 'Complete: the run went well'
    docs = {'analysis': ANALYSIS, 'summary': summary}
    assert len(p.nums) > 30
    for src, path, scale, text in p.nums:
        assert shown_equals(text, lookup(docs[src], path), scale), (src, path, text)
    srcs = {(s, json.loads(path)[0]) for s, path, *_ in p.nums}
    assert {('analysis', 'frequency_steps'), ('analysis', 'step_comparison'),
            ('summary', 'bag'), ('summary', 'nodes')} <= srcs
    assert 'class="missed"' in page                  # the step the rig did not reach
    assert '<script>/* plotly */</script>' in page and 'id="batwing-plots"' in page


def test_a_failed_run_page_says_first_what_went_wrong(tmp_path):
    summary = {'run_dir': str(tmp_path), 'duration_s': 60.0, 'ran_s': 3.0, 'stop_s': 0.4,
               'port': '/dev/ttyNOPE', 'domain_id': 22, 'stopped_by': '', 'notes': [],
               'nodes': [], 'status': 'with problems',
               'problems': ['rig link never came up on /dev/ttyNOPE (link state CONNECTING)']}
    path = hr.write_page(tmp_path, summary)
    p = parse(path.read_text())
    assert p.h1 == 'Problem: rig link never came up on /dev/ttyNOPE (link state CONNECTING)'
    assert 'plotly' not in path.read_text().lower()      # nothing to plot: no script at all


def test_fit_table_only_for_a_fit_of_this_bag(tmp_path):
    bag = tmp_path / 'run' / 'bag'
    bag.mkdir(parents=True)
    report = tmp_path / 'run' / 'report'
    report.mkdir()
    analysis = dict(ANALYSIS, bag=str(bag))
    (report / 'analysis.json').write_text(json.dumps(analysis))
    fit = {'bag': str(bag), 'parameters': {
        'c_v_n_m_s': {'value': 2.7e-3, 'ci95': [2.5e-3, 2.9e-3], 'nominal': 2e-3},
        'motor.gear_ratio': {'value': None, 'ci95': None, 'nominal': 58.0,
                             'identifiable': False, 'see': 'K_t*gear_ratio'}},
        'residual_rms_a': {'nominal': 0.1188, 'fitted': 0.0103}}
    (tmp_path / 'run' / 'fit').mkdir()
    (tmp_path / 'run' / 'fit' / 'fit.json').write_text(json.dumps(dict(fit, bag='/other/bag')))
    assert 'id="fit-table"' not in hr.write_page(report).read_text()   # another bag's fit
    (tmp_path / 'run' / 'fit' / 'fit.json').write_text(json.dumps(fit))
    page = hr.write_page(report).read_text()
    assert 'id="fit-table"' in page and 'not separable' in page
    p = parse(page)
    fits = [n for n in p.nums if n[0] == 'fit']
    assert len(fits) >= 6
    for _, path, scale, text in fits:
        assert shown_equals(text, lookup(fit, path), scale), (path, text)


@pytest.mark.parametrize('value,text', [(None, 'n/a'), (float('nan'), 'n/a'), (True, 'yes'),
                                        (3, '3'), (3.38051, '3.381'), ('x', 'x')])
def test_fmt(value, text):
    assert hr.fmt(value) == text


def test_recording_info_reads_custom_data(tmp_path):
    (tmp_path / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  custom_data:\n'
        '    batwing.firmware_version: fake-rig 1.0\n'
        '    batwing.parameters.driver_node: \'{"rig_backend": "simavr"}\'\n')
    assert hr.recording_info(tmp_path) == {'firmware_version': 'fake-rig 1.0',
                                           'rig_backend': 'simavr'}
    assert hr.recording_info(Path(tmp_path / 'nothing')) == {}
