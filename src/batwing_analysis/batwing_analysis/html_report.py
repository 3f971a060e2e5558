"""``report/index.html``: a run's report as one page that opens from disk (no server, no network).

Written by ``batwing-analyze BAG --out DIR`` (from analysis.json and the decimated series in
plots.json) and again by ``batwing-run`` once its summary.json exists. Top down: the verdict
(complete, or each problem in one line: a failed run's page starts with what went wrong), what
ran, per profile step commanded against reached frequency and rig against twin, the
interactive plots (Plotly, its JavaScript inlined from the Python package: low-pass series of
rig and twin, return maps), the figures (the PNGs beside the page), the bag's topics, and
batwing-fit's parameter table where a fit of this bag is found.

Series are decimated for display by a min-max envelope (:func:`minmax_envelope`: each time bin
keeps its smallest and its largest sample, at their own times, so no peak is dropped); the
page keeps a finer copy (:data:`DETAIL_POINTS` at most) from which it re-decimates the visible
range when zoomed. Every figure on the page is an element ``.num`` naming where it comes from
(``data-src`` analysis | summary | fit, ``data-path`` its key path in that JSON, a JSON
array), so a test
can check the page against the JSON files.

No ROS: numpy, PyYAML, plotly's bundled plotly.min.js (tests: test_analysis_html_report.py,
tests/test_report_page_browser.py in Chromium).
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import math
from pathlib import Path
import sys
from typing import Any, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
import yaml

from batwing_analysis.figures import captions

PAGE = 'index.html'
PLOTS = 'plots.json'
#: points of a series as first drawn (2 per envelope bin)
DISPLAY_POINTS = 4000
#: points of a series the page keeps for zooming (the whole series when it has fewer)
DETAIL_POINTS = 200_000
MOTORS = ('upstroke', 'downstroke')
SOURCES = ('rig', 'twin')
COLOURS = {'rig': '#1f77b4', 'twin': '#ff7f0e'}


# --- decimation ------------------------------------------------------------------------------

def minmax_envelope(t: ArrayLike, x: ArrayLike, max_points: int = DISPLAY_POINTS
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The finite samples of (t, x) (t non-decreasing) decimated to at most ``max_points``: in
    each of ``max_points // 2`` equal time bins the smallest and the largest sample, at their
    own times and in time order (one sample where they coincide). Every bin's extremes are
    kept, so no peak is dropped; a series with at most ``max_points`` samples is returned
    whole."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(t) & np.isfinite(x)
    t, x = t[ok], x[ok]
    if t.size <= max_points:
        return t, x
    bins = max(1, max_points // 2)
    edges = np.linspace(t[0], t[-1], bins + 1)
    starts = np.searchsorted(t, edges[:-1], side='left')
    starts[0] = 0
    ends = np.append(starts[1:], t.size)
    keep: list[int] = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        if b <= a:
            continue
        seg = x[a:b]
        i, j = a + int(np.argmin(seg)), a + int(np.argmax(seg))
        keep.extend((i,) if i == j else sorted((i, j)))
    idx = np.asarray(keep, dtype=np.int64)
    return t[idx], x[idx]


def _b64(x: NDArray[np.float64]) -> str:
    """Little-endian float32, base64 (the page decodes it into a Float32Array)."""
    return base64.b64encode(np.asarray(x, dtype='<f4').tobytes()).decode('ascii')


def _unb64(text: str) -> NDArray[np.float32]:
    return np.frombuffer(base64.b64decode(text), dtype='<f4')


def series_trace(t: ArrayLike, x: ArrayLike, t0: float) -> dict[str, Any]:
    """One line of the time-series plot: the display envelope and the zoom copy, times from
    ``t0`` (float32, base64), with their sizes and the series' own extremes."""
    tt = np.asarray(t, dtype=np.float64) - t0
    xx = np.asarray(x, dtype=np.float64)
    dt, dx = minmax_envelope(tt, xx, DETAIL_POINTS)
    vt, vx = minmax_envelope(dt, dx, DISPLAY_POINTS)
    finite = xx[np.isfinite(xx)]
    return {'display_t': _b64(vt), 'display_x': _b64(vx), 'display_n': int(vt.size),
            'detail_t': _b64(dt), 'detail_x': _b64(dx), 'detail_n': int(dt.size),
            'samples': int(finite.size),
            'max': float(finite.max()) if finite.size else None,
            'min': float(finite.min()) if finite.size else None}


def plots_doc(series: dict[str, dict[str, Any]], signals: dict[str, Any]) -> dict[str, Any]:
    """plots.json: the page's interactive plots from batwing-analyze's series (zero-phase
    low-pass, ``series[name]['filtered']``) and analysis.json's signals (return maps: each
    signal's primary map, (peak n, peak n+1))."""
    starts = [float(s['t'][0]) for s in series.values() if len(s['t'])]
    t0 = min(starts) if starts else 0.0
    ts: dict[str, dict[str, Any]] = {}
    for motor in MOTORS:
        for source in SOURCES:
            s = series.get(f'{source}/{motor}')
            if s is not None and len(s['t']):
                ts.setdefault(motor, {})[source] = series_trace(s['t'], s['filtered'], t0)
    maps: dict[str, dict[str, Any]] = {}
    for name, sig in signals.items():
        source, _, what = name.partition('/')
        m = (sig.get('maps') or {}).get(sig.get('primary', ''))
        if m is None or len(m['peaks']['value']) < 2:
            continue
        v = [float(a) for a in m['peaks']['value']]
        tv = [float(a) - t0 for a in m['peaks']['time_s']]
        maps.setdefault(what, {})[source] = {
            'stroke': sig.get('primary', ''), 'unit': sig.get('unit', ''),
            'x': v[:-1], 'y': v[1:], 't': tv[1:], 'n': len(v) - 1}
    return {'t0_s': t0, 'display_points': DISPLAY_POINTS, 'detail_points': DETAIL_POINTS,
            'timeseries': ts, 'return_maps': maps}


# --- what the page reads ---------------------------------------------------------------------

def recording_info(bag: Path | str | None) -> dict[str, Any]:
    """The run's facts a bag's metadata.yaml keeps in custom_data (batwing-run's recorder):
    firmware, protocol, rig port, hardware-free, rig backend, git revision, start. {} where
    there is no readable metadata."""
    if not bag:
        return {}
    try:
        meta = yaml.safe_load((Path(bag) / 'metadata.yaml').read_text())
        cd = (meta['rosbag2_bagfile_information'].get('custom_data') or {})
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}
    out: dict[str, Any] = {}
    for key in ('firmware_version', 'protocol_version', 'rig_port', 'hardware_free',
                'git_revision', 'started'):
        if f'batwing.{key}' in cd:
            out[key] = str(cd[f'batwing.{key}'])
    try:
        driver = json.loads(cd.get('batwing.parameters.driver_node', '{}'))
        if isinstance(driver, dict) and 'rig_backend' in driver:
            out['rig_backend'] = str(driver['rig_backend'])
    except ValueError:
        pass
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def find_fit(bag: str | None, report_dir: Path, extra: Iterable[Path] = ()
             ) -> tuple[Path, dict[str, Any]] | None:
    """batwing-fit's fit.json for this bag: one given (``extra``), else in the report folder,
    the run folder (the bag's parent) or a folder beside them, whose ``bag`` is this bag (a
    fit.json without ``bag`` counts only inside the run folder)."""
    here = Path(bag).resolve() if bag else None
    cands = [Path(p) for p in extra]
    for d in [report_dir] + ([here.parent] if here else []):
        cands += [d / 'fit.json'] + sorted(d.glob('*/fit.json'))
    seen = set()
    for c in cands:
        if c in seen or not c.is_file():
            continue
        seen.add(c)
        doc = _read_json(c)
        if not isinstance(doc, dict) or 'parameters' not in doc:
            continue
        named = doc.get('bag')
        if c in [Path(p) for p in extra]:
            return c, doc
        if here is not None and named and Path(named).resolve() == here:
            return c, doc
        if here is not None and not named and here.parent in c.resolve().parents:
            return c, doc
    return None


# --- HTML pieces -----------------------------------------------------------------------------

def fmt(value: Any) -> str:
    """A figure on the page: 4 significant digits, 'n/a' where undetermined, yes/no."""
    if value is None:
        return 'n/a'
    if isinstance(value, bool):
        return 'yes' if value else 'no'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return f'{value:.4g}' if math.isfinite(value) else 'n/a'
    return str(value)


def _get(doc: Any, path: Sequence[Any]) -> Any:
    for k in path:
        if isinstance(doc, dict):
            doc = doc.get(k)
        elif isinstance(doc, list) and isinstance(k, int) and 0 <= k < len(doc):
            doc = doc[k]
        else:
            return None
    return doc


class _Num:
    """``.num`` elements: a JSON value shown with its source and key path."""

    def __init__(self, src: str, doc: Any) -> None:
        self.src, self.doc = src, doc

    def __call__(self, *path: Any, scale: float = 1.0) -> str:
        v = _get(self.doc, path)
        shown = v * scale if isinstance(v, (int, float)) and not isinstance(v, bool) \
            and scale != 1.0 else v
        attr = json.dumps(list(path))
        extra = f' data-scale="{scale:g}"' if scale != 1.0 else ''
        return (f'<span class="num" data-src="{self.src}" data-path="{html.escape(attr)}"'
                f'{extra}>{html.escape(fmt(shown))}</span>')


def _e(text: Any) -> str:
    return html.escape(str(text))


def verdict(summary: dict[str, Any] | None, analysis: dict[str, Any] | None
            ) -> tuple[bool, str, list[str], list[str]]:
    """(ok, the page's first line, problems, notes)."""
    if summary is not None:
        problems = [str(p) for p in summary.get('problems') or []]
        notes = [str(n) for n in summary.get('notes') or []]
        if problems:
            head = f'Problem: {problems[0]}' if len(problems) == 1 else \
                f'{len(problems)} problems: {problems[0]}; ...'
            return False, head, problems, notes
        return True, 'Complete: the run went well', [], notes
    if analysis is None:
        return False, 'Problem: no analysis.json and no summary.json in this folder', [], []
    problems = []
    replayed = analysis.get('twin_source') == 'replayed'
    for t in analysis.get('missing_topics') or []:
        if not (replayed and t.endswith('/sim/motor_currents')):
            problems.append(f'the bag has no {t}; analysed without it')
    for source, s in (analysis.get('sources') or {}).items():
        if s.get('sequence_gaps'):
            problems.append(f"{source} has {s['sequence_gaps']} sequence gaps in the bag")
    if analysis.get('twin_source') == 'none' and analysis.get('twin_replay'):
        problems.append('no twin to compare with: ' + str(analysis['twin_replay'].get('error')))
    notes = []
    if replayed:
        notes.append("twin replayed from the bag's rig samples (a rig-only bag)")
    differ = [c for c in analysis.get('orbit_check') or [] if c.get('differ')]
    if differ:
        notes.append('rig and twin sit on different orbits at ' + ', '.join(
            f"{fmt(c['commanded_hz'])} Hz (rig on orbit {c['rig_orbit']}, twin on orbit "
            f"{c['twin_orbit']})" for c in differ))
    missed = [s for s in analysis.get('frequency_steps') or [] if s.get('reached') is False]
    if missed:
        notes.append('the rig did not reach the commanded frequency at ' + ', '.join(
            f"{fmt(s['commanded_hz'])} Hz (reached {fmt(s['reached_hz'])} Hz)"
            for s in missed))
    if problems:
        return False, f'Problem: {problems[0]}', problems, notes
    return True, 'Complete: the bag analysed without problems', [], notes


def _what_ran(summary: dict[str, Any] | None, analysis: dict[str, Any] | None,
              rec: dict[str, Any]) -> str:
    S, A = _Num('summary', summary), _Num('analysis', analysis)
    rows: list[tuple[str, str]] = []
    if summary is not None:
        rows.append(('run folder', _e(summary.get('run_dir', ''))))
        rows.append(('duration', f"{S('ran_s')} s ran of {S('duration_s')} s asked; "
                                 f"stopped in {S('stop_s')} s"
                     + (f" (stopped early by {_e(summary['stopped_by'])})"
                        if summary.get('stopped_by') else '')))
        rows.append(('domain', f"ROS_DOMAIN_ID {S('domain_id')}"))
        rows.append(('rig', _e(summary.get('port') or 'hardware-free rig')))
    if analysis is not None:
        rows.append(('bag', _e(analysis.get('bag', ''))))
        for source in (analysis.get('sources') or {}):
            rows.append((f'{source} samples',
                         f"{A('sources', source, 'samples')} over "
                         f"{A('sources', source, 'duration_s')} s at "
                         f"{A('sources', source, 'sample_rate_hz_measured')} Hz, "
                         f"{A('sources', source, 'sequence_gaps')} sequence gaps"))
        rows.append(('twin', _e(analysis.get('twin_source', ''))))
    labels = {'rig_backend': 'rig backend', 'firmware_version': 'firmware',
              'protocol_version': 'protocol', 'hardware_free': 'hardware-free',
              'rig_port': 'rig port', 'git_revision': 'git revision', 'started': 'started'}
    for k, label in labels.items():
        if k in rec:
            rows.append((label, _e(rec[k])))
    body = ''.join(f'<tr><th>{k}</th><td>{v}</td></tr>' for k, v in rows)
    out = f'<table class="kv">{body}</table>'
    if summary is not None and summary.get('nodes'):
        nodes = ''.join(
            f"<tr><td>{_e(n.get('name'))}</td><td>{S('nodes', i, 'returncode')}</td>"
            f"<td>{'killed' if n.get('killed') else ''}</td>"
            f"<td class='path'>{_e(n.get('log', ''))}</td></tr>"
            for i, n in enumerate(summary['nodes']))
        out += ('<table id="nodes"><tr><th>node</th><th>exit status</th><th></th>'
                f'<th>log</th></tr>{nodes}</table>')
    return out


def _steps(analysis: dict[str, Any]) -> str:
    steps = analysis.get('frequency_steps') or []
    if not steps:
        return '<p>No profile steps (no flap commands or no rig crank phase in the bag).</p>'
    A = _Num('analysis', analysis)
    cmp = analysis.get('step_comparison') or []
    head = ('<tr><th rowspan="2">step</th><th rowspan="2">at [s]</th>'
            '<th rowspan="2">commanded [Hz]</th><th rowspan="2">rig reached [Hz]</th>'
            '<th rowspan="2">spread [Hz]</th><th rowspan="2">twin [Hz]</th>'
            '<th rowspan="2">reached</th><th rowspan="2">settled (rig / twin)</th>'
            + ''.join(f'<th colspan="5">{m} motor: rig against twin</th>' for m in MOTORS)
            + '</tr><tr>' + ''.join(
                '<th>cycles</th><th>lag [ms]</th><th>amplitude ratio</th>'
                '<th>RMS diff [A]</th><th>correlation</th>' for _ in MOTORS) + '</tr>')
    rows = []
    for i, s in enumerate(steps):
        c = cmp[i] if i < len(cmp) else {}
        settled = ' / '.join(
            f"{A('step_comparison', i, 'settled', src)}" for src in SOURCES
            if src in (c.get('settled') or {})) or 'n/a'
        cells = [str(i + 1), A('frequency_steps', i, 't_s'),
                 A('frequency_steps', i, 'commanded_hz'), A('frequency_steps', i, 'reached_hz'),
                 A('frequency_steps', i, 'reached_spread_hz'),
                 A('frequency_steps', i, 'twin_hz'), A('frequency_steps', i, 'reached'),
                 settled]
        for m in MOTORS:
            p = ('step_comparison', i, 'motors', m)
            cells += [A(*p, 'cycles'), A(*p, 'phase_lag_s', scale=1e3),
                      A(*p, 'amplitude_ratio'), A(*p, 'rms_difference_a'),
                      A(*p, 'correlation')]
        cls = ' class="missed"' if s.get('reached') is False else ''
        rows.append(f'<tr{cls}>' + ''.join(f'<td>{x}</td>' for x in cells) + '</tr>')
    whole = ''
    if analysis.get('comparison'):
        cells = []
        for m in MOTORS:
            p = ('comparison', m)
            cells += [A(*p, 'cycles'), A(*p, 'phase_lag_s_mean', scale=1e3),
                      A(*p, 'amplitude_ratio_mean'), A(*p, 'rms_difference_a_mean'),
                      A(*p, 'correlation_mean')]
        whole = ('<tr class="whole"><td colspan="8">whole run</td>'
                 + ''.join(f'<td>{x}</td>' for x in cells) + '</tr>')
    return (f'<div class="wide"><table id="steps">{head}{"".join(rows)}{whole}</table></div>'
            + _orbits(analysis) +
            '<p class="hint">Reached: the rig\'s crank over the step\'s settled part (from 1 s '
            'after the ramp); settled: the step\'s peaks of each motor\'s own stroke form a '
            'periodic orbit (both motors); rig against twin: mean over the twin cycles starting '
            'in that part (lag positive when the rig lags; waveforms at equal crank angle).</p>')


def _orbits(analysis: dict[str, Any]) -> str:
    """Per step where the model has two orbits or more: the one rig and twin sit on."""
    from batwing_analysis.orbit_check import OrbitCheck
    checks = [OrbitCheck.from_dict(c) for c in analysis.get('orbit_check') or []
              if c.get('orbits', 0) > 1]
    if not checks:
        return ''
    items = ''.join(f'<li class="{"missed" if c.differ else ""}">{_e(c.line())}</li>'
                    for c in checks)
    return (f'<ul id="orbits">{items}</ul><p class="hint">Orbits: where the model has two '
            'settled orbits at a step\'s frequency, the one whose currents match each '
            'source\'s over the end of the settled part best: one shadow wing per orbit driven '
            'by the rig\'s crank, compared after gain, offset and lag, a source on an orbit '
            'when its residual is below 0.7 x the other\'s (batwing_analysis.orbit_check); '
            'the twin follows the rig\'s (sim_node orbit_follow).</p>')


def _topics(summary: dict[str, Any] | None, analysis: dict[str, Any] | None) -> str:
    if summary is not None and (summary.get('bag') or {}).get('topics'):
        S = _Num('summary', summary)
        bag = summary['bag']
        rows = ''.join(
            f"<tr><td>{_e(name)}</td><td>{_e(t.get('type'))}</td>"
            f"<td>{S('bag', 'topics', name, 'count')}</td>"
            f"<td>{S('bag', 'topics', name, 'rate_hz')}</td></tr>"
            for name, t in sorted(bag['topics'].items()))
        head = (f"<p>{S('bag', 'message_count')} messages over {S('bag', 'duration_s')} s, "
                f"{S('bag', 'size_bytes', scale=1e-6)} MB</p>")
    elif analysis is not None and analysis.get('topics'):
        A = _Num('analysis', analysis)
        rows = ''.join(
            f"<tr><td>{_e(name)}</td><td>{_e(t.get('type'))}</td>"
            f"<td>{A('topics', name, 'messages')}</td>"
            f"<td>{A('topics', name, 'rate_hz')}</td></tr>"
            for name, t in sorted(analysis['topics'].items()))
        head = ''
    else:
        return '<p>No bag.</p>'
    return (f'{head}<table id="topics"><tr><th>topic</th><th>type</th><th>messages</th>'
            f'<th>rate [Hz]</th></tr>{rows}</table>')


def _fit(fit: tuple[Path, dict[str, Any]] | None) -> str:
    if fit is None:
        return ''
    path, doc = fit
    F = _Num('fit', doc)
    rows = []
    for name, p in (doc.get('parameters') or {}).items():
        ci = p.get('ci95') or [None, None]
        ident = '' if p.get('identifiable', True) else f"not separable (see {_e(p.get('see'))})"
        rows.append(f"<tr><td>{_e(name)}</td><td>{F('parameters', name, 'value')}</td>"
                    + (f"<td>{F('parameters', name, 'ci95', 0)}</td>"
                       f"<td>{F('parameters', name, 'ci95', 1)}</td>" if ci[0] is not None
                       else '<td>n/a</td><td>n/a</td>')
                    + f"<td>{F('parameters', name, 'nominal')}</td><td>{ident}</td></tr>")
    res = doc.get('residual_rms_a') or {}
    tail = (f"<p>Residual RMS: nominal {F('residual_rms_a', 'nominal', scale=1e3)} mA, "
            f"fitted {F('residual_rms_a', 'fitted', scale=1e3)} mA</p>" if res else '')
    return (f'<section id="fit"><h2>batwing-fit of this bag</h2>'
            f'<p class="path">{_e(path)}</p>'
            f'<table id="fit-table"><tr><th>parameter</th><th>value</th><th>95 % low</th>'
            f'<th>95 % high</th><th>nominal</th><th></th></tr>{"".join(rows)}</table>'
            f'{tail}</section>')


def _figures(report_dir: Path, analysis: dict[str, Any] | None) -> str:
    names = set((analysis or {}).get('figures') or [])
    items = [(f, cap) for f, cap in captions()      # the figure registry, in page order
             if f in names and (report_dir / f).is_file()]
    if not items:
        return '<p>No figures.</p>'
    return '<div class="figures">' + ''.join(
        f'<figure><a href="{_e(f)}"><img src="{_e(f)}" alt="{_e(cap)}"></a>'
        f'<figcaption>{_e(cap)} ({_e(f)})</figcaption></figure>' for f, cap in items) + '</div>'


def _plot_divs(plots: dict[str, Any] | None) -> str:
    if not plots:
        return '<p>No interactive plots (no plots.json).</p>'
    divs = [f'<div class="plot" id="ts-{m}"></div>' for m in MOTORS
            if m in plots.get('timeseries', {})]
    maps = [f'<div class="plot map" id="map-{_e(w)}"></div>'
            for w in plots.get('return_maps', {})]
    return ('<h3>Low-pass currents (zoom: drag; pan: shift-drag; reset: double-click)</h3>'
            + ''.join(divs) + '<h3>Return maps (peak n+1 against peak n)</h3>'
            + '<div class="maps">' + ''.join(maps) + '</div>')


CSS = """
body{font-family:system-ui,-apple-system,'DejaVu Sans',sans-serif;margin:0 auto;max-width:1400px;
padding:0 1.2em 3em;color:#222}
h1{font-size:1.5em;padding:.5em .7em;border-radius:6px;margin-top:.8em}
h1.ok{background:#e3f4e3;border-left:8px solid #2e8b2e}
h1.bad{background:#fde8e8;border-left:8px solid #c62828}
h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0;font-size:.92em}
td,th{border:1px solid #ddd;padding:.25em .5em;text-align:right}
th{background:#f4f4f4}
table.kv th{text-align:left}
table.kv td,#nodes td,#topics td{text-align:left}
td .num{font-variant-numeric:tabular-nums}
tr.missed{background:#fff3e0}
tr.whole{font-weight:600;background:#fafafa}
ul.problems li{color:#b71c1c}
.path{font-family:monospace;font-size:.85em;color:#555;word-break:break-all}
.hint{font-size:.85em;color:#555}
.wide{overflow-x:auto;max-width:100%}
.plot{width:100%;height:360px}
.maps{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(420px,100%),1fr));gap:1em}
.plot.map{height:460px}
.figures{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(520px,100%),1fr));gap:1em}
figure{margin:0}
figure img{width:100%;height:auto;border:1px solid #eee}
#steps th,#steps td{padding:.2em .35em}
figcaption{font-size:.85em;color:#444}
"""

JS = r"""
(function(){
'use strict';
const P = JSON.parse(document.getElementById('batwing-plots').textContent);
function f32(b64){const s=atob(b64);const u=new Uint8Array(s.length);
  for(let i=0;i<s.length;i++)u[i]=s.charCodeAt(i);return new Float32Array(u.buffer);}
function lowerBound(a,v){let lo=0,hi=a.length;while(lo<hi){const m=(lo+hi)>>1;
  if(a[m]<v)lo=m+1;else hi=m;}return lo;}
function upperBound(a,v){let lo=0,hi=a.length;while(lo<hi){const m=(lo+hi)>>1;
  if(a[m]<=v)lo=m+1;else hi=m;}return lo;}
// min-max envelope of t/x over [a, b] into at most n points (html_report.minmax_envelope)
function envelope(t,x,a,b,n){
  const i0=lowerBound(t,a),i1=upperBound(t,b);
  if(i1-i0<=n)return [t.subarray(i0,i1),x.subarray(i0,i1)];
  const bins=Math.max(1,n>>1),ta=t[i0],w=(t[i1-1]-ta)/bins;
  const ot=[],ox=[];let i=i0;
  for(let k=0;k<bins&&i<i1;k++){
    const edge=(k===bins-1)?Infinity:ta+(k+1)*w;
    let lo=i,hi=i;
    for(;i<i1&&t[i]<edge;i++){if(x[i]<x[lo])lo=i;if(x[i]>x[hi])hi=i;}
    if(i===lo&&i===hi){continue;}
    const p=lo===hi?[lo]:(lo<hi?[lo,hi]:[hi,lo]);
    for(const j of p){ot.push(t[j]);ox.push(x[j]);}
  }
  return [Float32Array.from(ot),Float32Array.from(ox)];
}
const cfg={responsive:true,displaylogo:false,scrollZoom:true};
const tsDivs=[];
for(const motor of Object.keys(P.timeseries)){
  const div=document.getElementById('ts-'+motor);if(!div)continue;
  const traces=[],full=[];
  for(const src of Object.keys(P.timeseries[motor])){
    const s=P.timeseries[motor][src];
    const d={t:f32(s.detail_t),x:f32(s.detail_x),vt:f32(s.display_t),vx:f32(s.display_x)};
    full.push(d);
    traces.push({type:'scatter',mode:'lines',name:src,x:d.vt,y:d.vx,
      line:{color:src==='rig'?'#1f77b4':'#ff7f0e',width:1.2,simplify:false},
      hovertemplate:src+' %{y:.4f} A at %{x:.3f} s<extra></extra>'});
  }
  const layout={title:{text:motor+' motor: low-pass current, rig and twin',x:0.02,
    xanchor:'left'},margin:{l:60,r:20,t:40,b:80},xaxis:{title:{text:'time [s]'}},
    yaxis:{title:{text:'current [A]'}},hovermode:'closest',legend:{orientation:'h',y:-0.3}};
  Plotly.newPlot(div,traces,layout,cfg);
  div._batwing={full:full};
  tsDivs.push(div);
}
// zoom: the visible range re-decimated from the finer copy; x ranges linked across motors
let syncing=false;
function redecimate(div,range){
  const full=div._batwing.full,xs=[],ys=[];
  for(const d of full){
    if(range){const e=envelope(d.t,d.x,range[0],range[1],P.display_points);
      xs.push(e[0]);ys.push(e[1]);}
    else{xs.push(d.vt);ys.push(d.vx);}
  }
  return Plotly.restyle(div,{x:xs,y:ys});
}
for(const div of tsDivs){
  div.on('plotly_relayout',function(ev){
    if(syncing)return;
    let range=null;
    if(ev['xaxis.range[0]']!==undefined)range=[ev['xaxis.range[0]'],ev['xaxis.range[1]']];
    else if(ev['xaxis.range'])range=ev['xaxis.range'];
    else if(!ev['xaxis.autorange'])return;
    syncing=true;
    const jobs=[];
    for(const d of tsDivs){
      jobs.push(redecimate(d,range));
      if(d!==div)jobs.push(Plotly.relayout(d,range?{'xaxis.range':range}:{'xaxis.autorange':true}));
    }
    Promise.all(jobs).then(function(){syncing=false;window.batwingZoomed=range;});
  });
}
for(const what of Object.keys(P.return_maps)){
  const div=document.getElementById('map-'+what);if(!div)continue;
  const traces=[];let lo=Infinity,hi=-Infinity,unit='';
  for(const src of Object.keys(P.return_maps[what])){
    const m=P.return_maps[what][src];unit=m.unit;
    for(const v of m.x.concat(m.y)){lo=Math.min(lo,v);hi=Math.max(hi,v);}
    traces.push({type:'scatter',mode:'markers',name:src+' ('+(m.stroke||'peaks')+')',
      x:m.x,y:m.y,customdata:m.t,marker:{size:6,color:src==='rig'?'#1f77b4':'#ff7f0e',
      opacity:0.75},hovertemplate:src+': peak n %{x:.4f}, n+1 %{y:.4f} '+m.unit+
      ' at %{customdata:.2f} s<extra></extra>'});
  }
  const pad=0.05*(hi-lo||1);
  const layout={title:{text:what+': return map',x:0.02,xanchor:'left'},
    margin:{l:60,r:20,t:40,b:90},
    xaxis:{title:{text:'peak n ['+unit+']'}},yaxis:{title:{text:'peak n+1 ['+unit+']'},
    scaleanchor:'x'},hovermode:'closest',legend:{orientation:'h',y:-0.22},
    shapes:[{type:'line',x0:lo-pad,y0:lo-pad,x1:hi+pad,y1:hi+pad,
      line:{dash:'dash',width:1,color:'#444'}}]};
  Plotly.newPlot(div,traces,layout,cfg);
}
window.batwingReady=true;
})();
"""


def render(report_dir: Path, analysis: dict[str, Any] | None, summary: dict[str, Any] | None,
           plots: dict[str, Any] | None, fit: tuple[Path, dict[str, Any]] | None = None,
           plotly_js: str | None = None) -> str:
    """The page's HTML (everything inlined but the PNGs, which sit beside it)."""
    ok, head, problems, notes = verdict(summary, analysis)
    bag = (analysis or {}).get('bag') or ((summary or {}).get('bag') or {}).get('path')
    rec = recording_info(bag)
    title = 'batwing run' if summary is not None else 'batwing analysis'
    where = (summary or {}).get('run_dir') or bag or str(report_dir)
    parts = [f'<h1 id="verdict" class="{"ok" if ok else "bad"}">{_e(head)}</h1>']
    if problems:
        parts.append('<ul class="problems" id="problems">'
                     + ''.join(f'<li>{_e(p)}</li>' for p in problems) + '</ul>')
    if notes:
        parts.append('<ul class="notes" id="notes">'
                     + ''.join(f'<li>{_e(n)}</li>' for n in notes) + '</ul>')
    parts.append(f'<h2>What ran</h2>{_what_ran(summary, analysis, rec)}')
    if analysis is not None:
        parts.append(f'<h2>Profile steps: commanded against reached, rig against twin</h2>'
                     f'{_steps(analysis)}')
        parts.append(f'<h2>Interactive plots</h2>{_plot_divs(plots)}')
        parts.append(f'<h2>Figures</h2>{_figures(report_dir, analysis)}')
    parts.append(f'<h2>Bag topics</h2>{_topics(summary, analysis)}')
    parts.append(_fit(fit))
    scripts = ''
    if analysis is not None and plots:
        js = plotly_js if plotly_js is not None else plotly_source()
        data = json.dumps(plots, separators=(',', ':')).replace('</', '<\\/')
        scripts = (f'<script>{js}</script>\n'
                   f'<script type="application/json" id="batwing-plots">{data}</script>\n'
                   f'<script>{JS}</script>')
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f'<title>{_e(title)}: {_e(Path(str(where)).name or where)}</title>'
            f'<style>{CSS}</style></head><body>\n' + '\n'.join(parts)
            + f'\n<p class="hint">{_e(title)} of {_e(where)}; report folder '
              f'{_e(report_dir)}</p>\n{scripts}\n</body></html>\n')


def plotly_source() -> str:
    """plotly.min.js as shipped by the plotly Python package (pinned in requirements.txt)."""
    from plotly.offline import get_plotlyjs
    return get_plotlyjs()


def write_page(report_dir: Path, summary: dict[str, Any] | None = None,
               fit_files: Iterable[Path] = ()) -> Path:
    """Render ``report_dir/index.html`` from the folder's analysis.json and plots.json (if
    there), the run's ``summary`` (else the folder's summary.json, if there) and the fit of
    the bag (:func:`find_fit`). OSError where it cannot be written."""
    report_dir = Path(report_dir)
    analysis = _read_json(report_dir / 'analysis.json')
    if summary is None:
        summary = _read_json(report_dir / 'summary.json')
    plots = _read_json(report_dir / PLOTS)
    bag = (analysis or {}).get('bag') or ((summary or {}).get('bag') or {}).get('path')
    fit = find_fit(bag, report_dir, fit_files)
    text = render(report_dir, analysis if isinstance(analysis, dict) else None,
                  summary if isinstance(summary, dict) else None,
                  plots if isinstance(plots, dict) else None, fit)
    path = report_dir / PAGE
    report_dir.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding='utf-8')
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog='python -m batwing_analysis.html_report',
        description='(Re)write REPORT/index.html from its analysis.json, plots.json, '
                    'summary.json and a fit.json of the bag.')
    ap.add_argument('report', type=Path)
    ap.add_argument('--fit', type=Path, action='append', default=[],
                    help="batwing-fit's fit.json of the bag (default: looked for)")
    args = ap.parse_args(argv)
    try:
        path = write_page(args.report, fit_files=args.fit)
    except OSError as exc:
        print(f'html_report: error: {exc}', file=sys.stderr)
        return 1
    print(f'wrote {path}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
