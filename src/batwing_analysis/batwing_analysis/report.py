"""Paper-style figures of an analysed run (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLOURS = {'rig': 'tab:blue', 'twin': 'tab:orange'}


def timeseries_figure(path: Path, series: dict[str, dict[str, Any]], title: str) -> Path:
    """Low-pass time series of both motors (the paper's Fig. 5/6): raw faint, filtered bold.

    ``series``: {"rig/upstroke": {"t": ..., "raw": ..., "filtered": ...}, ...}.
    """
    fig, axes = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    t0 = min(float(s['t'][0]) for s in series.values() if len(s['t']))
    for ax, motor in zip(axes, ('upstroke', 'downstroke')):
        for name, s in series.items():
            source, m = name.split('/', 1)
            if m != motor or not len(s['t']):
                continue
            c = COLOURS.get(source, 'k')
            ax.plot(s['t'] - t0, s['raw'], color=c, alpha=0.25, lw=0.5)
            ax.plot(s['t'] - t0, s['filtered'], color=c, lw=1.2, label=f'{source} (low-pass)')
        ax.set_ylabel(f'{motor} current [A]')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right')
    axes[-1].set_xlabel('time [s]')
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def return_map_figure(path: Path, peaks: dict[str, tuple[np.ndarray, str]]) -> Path:
    """Return maps (peak n, peak n+1) per signal, first half and second half coloured apart
    (the paper's Fig. 7). ``peaks``: {signal: (values, unit)}."""
    names = [n for n, (v, _) in peaks.items() if len(v) >= 2]
    cols = max(1, min(2, len(names)))
    rows = max(1, (len(names) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.5 * rows), squeeze=False)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax, name in zip(axes.flat, names):
        v, unit = peaks[name]
        x, y = v[:-1], v[1:]
        half = v.size // 2
        ax.scatter(x[:half], y[:half], s=14, color='tab:blue', label='first half')
        ax.scatter(x[half:], y[half:], s=14, color='tab:red', label='second half')
        lo, hi = float(v.min()), float(v.max())
        pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1e-3)
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], 'k--', lw=0.8, label='diagonal')
        ax.set_xlabel(f'peak n [{unit}]')
        ax.set_ylabel(f'peak n+1 [{unit}]')
        ax.set_title(name)
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def overlay_figure(path: Path, series: dict[str, dict[str, Any]],
                   comparisons: dict[str, list[Any]], seconds: float = 3.0) -> Path:
    """Rig against twin: filtered currents over the last seconds, and lag/ratio per cycle."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 6))
    for col, motor in enumerate(('upstroke', 'downstroke')):
        ax = axes[0, col]
        for source in ('rig', 'twin'):
            s = series.get(f'{source}/{motor}')
            if s is None or not len(s['t']):
                continue
            sel = s['t'] >= s['t'][-1] - seconds
            ax.plot(s['t'][sel] - s['t'][sel][0], s['filtered'][sel],
                    color=COLOURS[source], label=source)
        ax.set_title(f'{motor}: rig against twin (last {seconds:g} s)')
        ax.set_xlabel('time [s]')
        ax.set_ylabel('current [A]')
        ax.grid(alpha=0.3)
        ax.legend()
        ax = axes[1, col]
        cyc = comparisons.get(motor, [])
        if cyc:
            t = [c.cycle_start_s - cyc[0].cycle_start_s for c in cyc]
            ax.plot(t, [c.phase_lag_s * 1e3 for c in cyc], 'o-', ms=3, label='lag [ms]')
            ax2 = ax.twinx()
            ax2.plot(t, [c.amplitude_ratio for c in cyc], 's-', ms=3, color='tab:green',
                     label='amplitude ratio')
            ax2.set_ylabel('amplitude ratio rig/twin')
        ax.set_xlabel('cycle start [s]')
        ax.set_ylabel('phase lag rig behind twin [ms]')
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
