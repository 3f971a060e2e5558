"""Paper-style figures of an analysed run (matplotlib, Agg backend: no display needed).

Every figure stays legible from a minute to hours of flapping: time series longer than
``DETAIL_S`` are drawn as their min-max envelope per pixel column, detail comes from the
settling windows (the first seconds after each frequency step) and the last cycles, and the
peaks are drawn as points (one per stroke per cycle), never as lines through thousands of
cycles.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Mapping, Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from batwing_common.figures import save_figure  # noqa: E402

if TYPE_CHECKING:
    from batwing_analysis.result import MotorComparison, Series, SignalResult

COLOURS = {'rig': 'tab:blue', 'twin': 'tab:orange'}
STROKE_STYLE = {'upstroke': ('o', 'upstroke'), 'downstroke': ('v', 'downstroke'),
                '': ('o', 'peaks (phase unknown)'), 'section': ('s', 'section')}
DETAIL_S = 30.0        # a series longer than this is drawn as its envelope
ENVELOPE_BINS = 800    # columns of the envelope
MAX_SETTLING_PANELS = 8


def envelope(t: np.ndarray, x: np.ndarray, bins: int = ENVELOPE_BINS
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin centre times, min, max) of the finite samples of x in ``bins`` equal time bins
    (empty bins are NaN)."""
    ok = np.isfinite(x) & np.isfinite(t)
    t, x = t[ok], x[ok]
    if t.size == 0:
        return np.empty(0), np.empty(0), np.empty(0)
    edges = np.linspace(t[0], t[-1], bins + 1)
    idx = np.clip(np.searchsorted(edges, t, side='right') - 1, 0, bins - 1)
    lo = np.full(bins, np.inf)
    hi = np.full(bins, -np.inf)
    np.minimum.at(lo, idx, x)
    np.maximum.at(hi, idx, x)
    empty = ~np.isfinite(lo)
    lo[empty] = np.nan
    hi[empty] = np.nan
    return 0.5 * (edges[:-1] + edges[1:]), lo, hi


def _t0(series: Mapping[str, Series]) -> float:
    return min(float(s.t[0]) for s in series.values() if s.t.size)


def timeseries_figure(path: Path, series: Mapping[str, Series], title: str) -> Path:
    """Low-pass time series of both motors (the paper's Fig. 5/6): raw faint, filtered bold;
    over more than DETAIL_S the filtered series' min-max envelope instead.

    ``series``: {"rig/upstroke": Series, ...}.
    """
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t0 = _t0(series)
    span = max(float(s.t[-1]) - t0 for s in series.values() if s.t.size)
    long_run = span > DETAIL_S
    for ax, motor in zip(axes, ('upstroke', 'downstroke')):
        for name, s in series.items():
            source, m = name.split('/', 1)
            if m != motor or not s.t.size:
                continue
            c = COLOURS.get(source, 'k')
            if long_run:
                tc, lo, hi = envelope(s.t - t0, s.filtered)
                ax.fill_between(tc, lo, hi, color=c, alpha=0.35, lw=0,
                                label=f'{source} (low-pass, min-max)')
            else:
                ax.plot(s.t - t0, s.raw, color=c, alpha=0.25, lw=0.5)
                ax.plot(s.t - t0, s.filtered, color=c, lw=1.2,
                        label=f'{source} (low-pass)')
        ax.set_ylabel(f'{motor} current [A]')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right')
    axes[-1].set_xlabel('time [s]')
    axes[0].set_title(title + (f' (envelope over {span / ENVELOPE_BINS:.2g} s columns)'
                               if long_run else ''))
    fig.tight_layout()
    save_figure(fig, path)
    return path


def frequency_steps(commands: list[tuple[float, bool, float]], t_start: float
                    ) -> list[tuple[float, float]]:
    """(time, frequency [Hz]) of each flap command that changes the frequency (a stop is a
    step to 0); the start of the record when there are none."""
    out: list[tuple[float, float]] = []
    f_now = 0.0
    for t, on, f in sorted(commands):
        f_new = f if on else 0.0
        if f_new != f_now:
            out.append((t, f_new))
            f_now = f_new
    return out or [(t_start, float('nan'))]


def settling_figure(path: Path, series: Mapping[str, Series],
                    steps: list[tuple[float, float]], window_s: float = 3.0) -> Path:
    """The first ``window_s`` after each frequency step, rig against twin, both motors (up
    to MAX_SETTLING_PANELS steps, evenly chosen, when there are more)."""
    shown = steps
    if len(steps) > MAX_SETTLING_PANELS:
        pick = np.linspace(0, len(steps) - 1, MAX_SETTLING_PANELS).round().astype(int)
        shown = [steps[i] for i in sorted(set(pick))]
    t0 = _t0(series)
    fig, axes = plt.subplots(2, len(shown), figsize=(3.2 * len(shown) + 1.5, 5.5),
                             squeeze=False, sharey='row')
    for col, (ts, f) in enumerate(shown):
        for row, motor in enumerate(('upstroke', 'downstroke')):
            ax = axes[row, col]
            for source in ('rig', 'twin'):
                s = series.get(f'{source}/{motor}')
                if s is None or not s.t.size:
                    continue
                sel = (s.t >= ts) & (s.t <= ts + window_s)
                ax.plot(s.t[sel] - ts, s.filtered[sel], color=COLOURS[source], lw=1.0,
                        label=source)
            if row == 0:
                head = f'{f:g} Hz' if np.isfinite(f) else 'start'
                ax.set_title(f'{head} at {ts - t0:.1f} s', fontsize=9)
            if col == 0:
                ax.set_ylabel(f'{motor} [A]')
            if row == 1:
                ax.set_xlabel('s after the step')
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    more = f' ({len(shown)} of {len(steps)} steps)' if len(shown) < len(steps) else ''
    fig.suptitle(f'settling after each frequency step, first {window_s:g} s{more}')
    fig.tight_layout()
    save_figure(fig, path)
    return path


def envelope_figure(path: Path, signals: Mapping[str, SignalResult],
                    steps: list[tuple[float, float]], t0: float) -> Path:
    """The peaks of each stroke over the whole run (one point per stroke per cycle) with the
    flap frequency: how the cycle's amplitude follows each step; the motor currents of
    ``signals`` only."""
    fig, axes = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    for ax, motor in zip(axes, ('upstroke', 'downstroke')):
        for source in ('rig', 'twin'):
            sig = signals.get(f'{source}/{motor}')
            for kind, m in (sig.maps if sig is not None else {}).items():
                if kind == 'section' or not m.count:
                    continue
                marker, label = STROKE_STYLE[kind]
                t = m.time_s - t0
                ax.scatter(t, m.value, s=4 if t.size > 2000 else 9, marker=marker,
                           color=COLOURS[source], alpha=0.6 if kind != motor else 1.0,
                           lw=0, label=f'{source}, {label}', rasterized=True)
        ax.set_ylabel(f'{motor} motor peaks [A]')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='lower right', markerscale=2)
        finite = [(t, f) for t, f in steps if np.isfinite(f)]
        if finite:
            ax2 = ax.twinx()
            ts = [t - t0 for t, _ in finite]
            fs = [f for _, f in finite]
            ax2.step(ts + [ax.get_xlim()[1]], fs + fs[-1:], where='post', color='k', lw=0.8,
                     alpha=0.5)
            ax2.set_ylabel('flap frequency [Hz]')
    axes[-1].set_xlabel('time [s]')
    axes[0].set_title('peak envelope over the run (one point per stroke per cycle)')
    fig.tight_layout()
    save_figure(fig, path)
    return path


def return_map_figure(path: Path, peaks: dict[str, tuple[dict[str, np.ndarray], str]],
                      title: str = '') -> Path:
    """Return maps (peak n, peak n+1) per signal, each stroke's points in their own marker,
    first half light and second half dark (the paper's Fig. 7). ``peaks``:
    {signal: ({kind: values}, unit)}."""
    names = [n for n, (by, _) in peaks.items() if any(len(v) >= 2 for v in by.values())]
    cols = max(1, min(2, len(names)))
    rows = max(1, (len(names) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.5 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    shades = {'upstroke': ('tab:cyan', 'tab:blue'), 'downstroke': ('magenta', 'tab:red'),
              '': ('tab:cyan', 'tab:blue'), 'section': ('tab:olive', 'tab:green')}
    for ax, name in zip(axes.flat, names):
        by, unit = peaks[name]
        allv = np.concatenate([np.asarray(v) for v in by.values() if len(v)])
        for kind, v in by.items():
            v = np.asarray(v)
            if v.size < 2:
                continue
            x, y = v[:-1], v[1:]
            half = v.size // 2
            marker, label = STROKE_STYLE[kind]
            light, dark = shades[kind]
            size = 6 if v.size > 2000 else 14
            ax.scatter(x[:half], y[:half], s=size, marker=marker, color=light,
                       label=f'{label}, first half', rasterized=True)
            ax.scatter(x[half:], y[half:], s=size, marker=marker, color=dark,
                       label=f'{label}, second half', rasterized=True)
        lo, hi = float(allv.min()), float(allv.max())
        pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1e-3)
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], 'k--', lw=0.8, label='diagonal')
        ax.set_xlabel(f'peak n [{unit}]')
        ax.set_ylabel(f'peak n+1 [{unit}]')
        ax.set_title(name)
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def tip_path_figure(path: Path, tip: np.ndarray) -> Path:
    """The twin's hand-tip path projected on the y-z plane (the paper's Fig. 4)."""
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(tip[:, 2], tip[:, 3], lw=0.8)
    ax.set_xlabel('y [m]')
    ax.set_ylabel('z [m]')
    ax.set_title('twin hand-tip path (y-z)')
    ax.set_aspect('equal', adjustable='datalim')
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    return path


def common_window(streams: Sequence[Series | None], seconds: float
                  ) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """(time from the window's start, filtered) of each stream over the last ``seconds`` they
    share, on one time axis (None for a stream without samples): two streams that end at
    different times are drawn at their true relative timing, never each from its own start."""
    ends = [float(s.t[-1]) for s in streams if s is not None and s.t.size]
    t_end = min(ends) if ends else 0.0
    out: list[tuple[np.ndarray, np.ndarray] | None] = []
    for s in streams:
        if s is None or not s.t.size:
            out.append(None)
            continue
        sel = (s.t >= t_end - seconds) & (s.t <= t_end)
        out.append((s.t[sel] - (t_end - seconds), s.filtered[sel]))
    return out


def overlay_figure(path: Path, series: Mapping[str, Series],
                   comparisons: Mapping[str, MotorComparison], seconds: float = 3.0) -> Path:
    """Rig against twin: filtered currents over the last ``seconds`` (a few cycles), and
    lag/ratio per cycle over the whole run (points)."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 6))
    for col, motor in enumerate(('upstroke', 'downstroke')):
        ax = axes[0, col]
        both = [series.get(f'{source}/{motor}') for source in ('rig', 'twin')]
        for source, xy in zip(('rig', 'twin'), common_window(both, seconds)):
            if xy is not None:
                ax.plot(*xy, color=COLOURS[source], label=source)
        ax.set_title(f'{motor}: rig against twin (last {seconds:.2g} s)')
        ax.set_xlabel('time [s]')
        ax.set_ylabel('current [A]')
        ax.grid(alpha=0.3)
        ax.legend()
        ax = axes[1, col]
        cmp = comparisons.get(motor)
        cyc = cmp.cycles if cmp is not None else ()
        if cyc:
            ms = 1.5 if len(cyc) > 1000 else 3
            t = [c.cycle_start_s - cyc[0].cycle_start_s for c in cyc]
            ax.plot(t, [c.phase_lag_s * 1e3 for c in cyc], 'o', ms=ms, label='lag [ms]',
                    rasterized=True)
            ax2 = ax.twinx()
            ax2.plot(t, [c.amplitude_ratio for c in cyc], 's', ms=ms, color='tab:green',
                     label='amplitude ratio', rasterized=True)
            ax2.set_ylabel('amplitude ratio rig/twin')
        ax.set_xlabel('cycle start [s]')
        ax.set_ylabel('phase lag rig behind twin [ms]')
        ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)
    return path
