"""batwing-fit BAG --out DIR: the twin's parameters identified from a rig bag.

Reads only what a rig's bag holds (/batwing/motor_currents, /batwing/flap_command,
/batwing/rig_status), fits the chosen parameters (batwing_fit.fit), and writes DIR/fit.json,
DIR/params.yaml (a wing parameter file for sim_node's params_file) and the figures. Progress
goes to stderr; a bag that cannot be fitted gets one line and exit status 1 (2: bad options);
a fit that converges to no answer (a parameter at its bound, a residual the twin cannot
explain, a rig that reports its wing off the model's domain) writes fit.json with
``verdict: refused`` and its reasons, no params.yaml, one line, exit status 3; a fit whose
twin does not have the rig's structure (``verdict: model_error``: a residual a length scale of
the links explains, held-out windows predicted much worse than the fitted ones) writes
everything, says why in one line and exits 5; anything unexpected is one line and exit
status 4, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys
import time
from typing import Any, Sequence

import yaml

from batwing_common.figures import save_figure
from batwing_fit import fit as fitlib
from batwing_fit.record import FitInputError, read_rig_bag

EXIT_INPUT = 1
EXIT_USAGE = 2
EXIT_REFUSED = 3
EXIT_INTERNAL = 4
EXIT_MODEL_ERROR = 5


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def fit_json(res: fitlib.FitResult) -> dict[str, Any]:
    """The fit.json document (issue #12's schema, plus the extras named in README.md)."""
    params: dict[str, Any] = {}
    hidden = {m for c in res.not_identifiable.values() for m in c['members']}
    for name in list(res.names) + [n for n in hidden if n not in res.names]:
        entry: dict[str, Any] = {'value': _num(res.values[name]),
                                 'ci95': [_num(v) for v in res.ci95[name]]
                                 if name in res.ci95 else None,
                                 'nominal': res.start[name]}
        if name in hidden:
            combo = next(k for k, c in res.not_identifiable.items() if name in c['members'])
            entry.update(value=None, ci95=None, identifiable=False, see=combo,
                         used=res.values[name])
        params[name] = entry
    params[fitlib.TIME_OFFSET] = {'value': res.time_offset_s,
                                  'ci95': list(res.ci95[fitlib.TIME_OFFSET]),
                                  'nominal': 0.0}
    return {
        'parameters': params,
        'residual_rms_a': {'nominal': res.residual_nominal_a, 'fitted': res.residual_fitted_a},
        'frequencies_hz': [w['frequency_hz'] for w in res.per_window],
        'correlations': res.correlations,
        'not_identifiable': res.not_identifiable,
        'per_frequency': res.per_window,
        'sensor_zero_a': {'upstroke': res.sensor_offsets_a[0],
                          'downstroke': res.sensor_offsets_a[1]},
        'nominal_time_offset_s': res.nominal_time_offset_s,
        'non_identifiable_correlation': fitlib.NON_IDENTIFIABLE_CORR,
        'correlation_matrix': res.correlation_matrix,
        'condition_number': _num(res.condition_number),
        'verdict': res.verdict,
        'reasons': list(res.reasons),
        'reason': refusal_line(res) if res.reasons else '',
        'bounds': {n: list(fitlib.bounds_of(n, res.start[n])) for n in res.start},
        'time_offset_range_ms': list(fitlib.TIME_OFFSET_RANGE_MS),
        'rejected_steps': res.rejected_steps,
        'dropped_windows': res.dropped_windows,
        'rig_events': res.rig_events,
        'duty_residual_rms': res.duty_residual_rms,
        'model_error': res.model_error,
        'drive_train_fixed': {k: v for k, v in res.drive_train.items() if k not in res.names},
        'orbit_choice': res.orbit_choice,
    }


def refusal_line(res: fitlib.FitResult) -> str:
    """The one line that says why a converged fit is no answer."""
    return 'no fit: ' + '; '.join(res.reasons)


def params_yaml(res: fitlib.FitResult, start_path: str | None, bag: str) -> str:
    """The wing parameter file: the start file with the fitted values in it."""
    from batwing_sim.params import load_raw
    from batwing_fit.twin_model import LENGTH_SCALE, LINKS, gearbox_loss_n_m, is_rig_key
    raw = load_raw(start_path)
    for name, value in res.values.items():
        if name.startswith('motor.'):
            raw.setdefault('motor', {})[name.split('.', 1)[1]] = float(value)
        elif name == LENGTH_SCALE:
            for key in LINKS:
                raw[key] = float(raw[key]) * float(value)
        elif not is_rig_key(name):
            raw[name] = float(value)
    # sim_node's motor model has no gearbox loss: its no-load current carries the fitted
    # gearbox loss at the fitted dwells' mean crank rate, referred to one motor while motoring
    motor = raw.setdefault('motor', {})
    freqs = [w['frequency_hz'] for w in res.per_window] or [2.5]
    omega = 2.0 * math.pi * sum(freqs) / len(freqs)
    loss = gearbox_loss_n_m(res.drive_train, omega)
    eq = loss / (2.0 * float(motor['gear_ratio']) * float(motor['efficiency'])
                 * float(motor['torque_constant_n_m_per_a']))
    i0 = float(motor['no_load_current_a'])
    motor['no_load_current_a'] = i0 + eq
    head = (f'# batwing-fit of {bag}: {", ".join(res.names)} fitted (fit.json beside this '
            f'file); the rest as in {start_path or "table1.yaml"}.\n'
            '# sim_node: -p params_file:=<this file> -p joint_damping_n_m_s:=-1.0 (else '
            'sim.yaml\'s 0.002 replaces c_v_n_m_s).\n'
            f'# motor.no_load_current_a: the fitted motor no-load current {i0:.4g} A plus the '
            f'gearbox loss {loss * 1e3:.3g} mN m (fit.json drive_train_fixed) referred to one '
            f'motor, {eq:.4g} A: sim_node models no gearbox loss.\n')
    if res.verdict == 'model_error':
        head += ('# MODEL ERROR (fit.json model_error): ' +
                 '; '.join(res.model_error['findings']) + '\n')
    for combo, c in res.not_identifiable.items():
        head += (f'# not separable by the data: {combo} = {c["value"]:.6g} (correlation '
                 f'{c["correlation"]:+.3f}); {c["members"][1]} kept at its start value.\n')
    return head + yaml.safe_dump(raw, sort_keys=False)


def figures(res: fitlib.FitResult, model: Any, out: Path) -> list[str]:
    """waveforms.png (measured vs nominal vs fitted per frequency), residual.png, table.png."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np
    wins = res.windows
    names = []
    n = len(wins)
    fig, axes = plt.subplots(2, n, figsize=(3.2 * n, 5.5), squeeze=False, sharey='row')
    for k, w in enumerate(wins):
        centers = (np.arange(w.bins)[w.counts > 0] + 0.5) * 360.0 / w.bins
        for row, (label, meas) in enumerate((('upstroke', w.up_a), ('downstroke', w.down_a))):
            ax = axes[row][k]
            pn = fitlib.Problem(model, [w], res.start, []).predict(
                w, res.start, res.nominal_time_offset_s)[row]
            pf = fitlib.Problem(model, [w], res.values, []).predict(
                w, res.values, res.time_offset_s)[row]
            ax.plot(centers, meas, 'k.', ms=3, label='rig (cycle mean)')
            ax.plot(centers, pn, 'C1-', lw=1, label='twin, nominal')
            ax.plot(centers, pf, 'C0-', lw=1.2, label='twin, fitted')
            orb = w.orbit.get('chosen') if w.orbit else None
            tag = ''
            if orb is not None and (w.orbit.get('orbits_found') or 0) > 1:
                tag = (f", orbit {orb['index']} of {w.orbit['orbits_found']}"
                       f"{' (off path)' if w.orbit.get('off_path') else ''}"
                       f"{' ambiguous' if w.orbit.get('ambiguous') else ''}")
            ax.set_title(f'{w.frequency_hz:g} Hz, {label}{tag}', fontsize=8 if tag else 9)
            ax.set_xlabel('crank phase [deg]')
            if k == 0:
                ax.set_ylabel('current [A]')
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, out / 'waveforms.png')
    names.append('waveforms.png')
    fig, ax = plt.subplots(figsize=(5, 3.5))
    f = [p['frequency_hz'] for p in res.per_window]
    ax.plot(f, [p['residual_rms_a']['nominal'] * 1e3 for p in res.per_window], 'C1o-',
            label='nominal twin')
    ax.plot(f, [p['residual_rms_a']['fitted'] * 1e3 for p in res.per_window], 'C0o-',
            label='fitted twin')
    ax.set_xlabel('flapping frequency [Hz]')
    ax.set_ylabel('current residual RMS [mA]')
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, out / 'residual.png')
    names.append('residual.png')
    rows = []
    for name in res.names:
        lo, hi = res.ci95[name]
        rows.append([name, f'{res.start[name]:.4g}', f'{res.values[name]:.4g}',
                     f'[{lo:.4g}, {hi:.4g}]'])
    for combo, c in res.not_identifiable.items():
        rows.append([combo, '', f'{c["value"]:.4g}', f'[{c["ci95"][0]:.4g}, '
                     f'{c["ci95"][1]:.4g}] (corr {c["correlation"]:+.2f})'])
    lo, hi = res.ci95[fitlib.TIME_OFFSET]
    rows.append([fitlib.TIME_OFFSET, '0', f'{res.time_offset_s:.4g}', f'[{lo:.3g}, {hi:.3g}]'])
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(rows) + 1))
    ax.axis('off')
    table = ax.table(cellText=rows, colLabels=['parameter', 'nominal', 'fitted', '95 % interval'],
                     loc='center')
    table.auto_set_font_size(False)
    table.set_fontsize(8)
    table.scale(1, 1.3)
    ax.set_title(f'residual RMS {res.residual_nominal_a * 1e3:.1f} mA nominal, '
                 f'{res.residual_fitted_a * 1e3:.1f} mA fitted', fontsize=9)
    fig.tight_layout()
    save_figure(fig, out / 'parameters.png')
    names.append('parameters.png')
    return names


def _one_line(exc: BaseException) -> str:
    return ' '.join(str(exc).split())


def _json_default(x: Any) -> Any:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return v if math.isfinite(v) else None


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog='batwing-fit', description=__doc__.splitlines()[0])
    ap.add_argument('bag', help='rosbag2 bag of a rig run (MCAP or sqlite3)')
    ap.add_argument('--out', type=Path, required=True, help='output directory')
    ap.add_argument('--fit', default=','.join(fitlib.DEFAULT_FIT), metavar='NAME,...',
                    help='parameters to fit, table1.yaml names (default: %(default)s)')
    ap.add_argument('--params', default=None, metavar='YAML',
                    help='starting wing parameter file (default: table1.yaml)')
    ap.add_argument('--bins', type=int, default=60, help='phase bins per cycle')
    ap.add_argument('--settle-cycles', type=float, default=6.0,
                    help='cycles skipped after each ramp before a dwell counts as steady')
    ap.add_argument('--no-figures', action='store_true')
    args = ap.parse_args(argv)
    args.fit_names = [n.strip() for n in args.fit.split(',') if n.strip()]
    if not args.fit_names:
        ap.error('--fit names no parameter')
    if args.bins < 8:
        ap.error(f'--bins must be >= 8, got {args.bins}')
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)

    def progress(msg: str) -> None:
        print(f'batwing-fit: {msg}', file=sys.stderr, flush=True)

    t0 = time.monotonic()
    try:
        from batwing_analysis.errors import BagError
        from batwing_sim.params import ParamsError
        from batwing_fit.twin_model import TwinModel
        try:
            model = TwinModel(args.params)
        except ParamsError as exc:
            raise FitInputError(f'--params: {exc}') from None
        progress(f'reading {args.bag}')
        rec = read_rig_bag(args.bag)
        progress(f'{rec.t_s.size} current samples over {rec.duration_s:.1f} s, '
                 f'{len(rec.commands)} flap commands, {rec.status_t_s.size} rig status')
        res = fitlib.fit(rec, args.fit_names, start=None, bins=args.bins,
                         settle_cycles=args.settle_cycles, model=model, progress=progress)
    except (FitInputError, BagError) as exc:
        print(f'batwing-fit: {_one_line(exc)}', file=sys.stderr)
        return EXIT_INPUT
    except Exception as exc:  # noqa: BLE001 - never a traceback: one line, a status
        print(f'batwing-fit: internal error on {args.bag}: {type(exc).__name__}: '
              f'{_one_line(exc)}', file=sys.stderr)
        return EXIT_INTERNAL
    args.out.mkdir(parents=True, exist_ok=True)
    doc = fit_json(res)
    doc['bag'] = str(Path(args.bag).resolve())    # names its bag for the run's index.html
    (args.out / 'fit.json').write_text(json.dumps(doc, indent=2, default=_json_default))
    if not res.ok:
        stale = args.out / 'params.yaml'
        if stale.exists():
            stale.unlink()
        print(f'batwing-fit: {args.bag}: {refusal_line(res)} (fit.json: verdict refused)',
              file=sys.stderr)
        return EXIT_REFUSED
    (args.out / 'params.yaml').write_text(params_yaml(res, args.params, str(args.bag)))
    if not args.no_figures:
        figures(res, model, args.out)
    progress(f'wrote {args.out}/fit.json, params.yaml and figures in '
             f'{time.monotonic() - t0:.1f} s')
    for name in res.names:
        lo, hi = res.ci95[name]
        print(f'{name}: {res.values[name]:.5g} [{lo:.5g}, {hi:.5g}] (nominal '
              f'{res.start[name]:.5g})')
    for combo, c in res.not_identifiable.items():
        print(f'{combo}: {c["value"]:.5g} (the data cannot separate them: correlation '
              f'{c["correlation"]:+.3f})')
    print(f'time offset: {res.time_offset_s * 1e3:.2f} ms; residual RMS '
          f'{res.residual_nominal_a * 1e3:.1f} mA nominal -> '
          f'{res.residual_fitted_a * 1e3:.1f} mA fitted')
    if res.verdict == 'model_error':
        print(f'batwing-fit: {args.bag}: model error: '
              + '; '.join(res.model_error['findings'])
              + ' (fit.json: verdict model_error)', file=sys.stderr)
        return EXIT_MODEL_ERROR
    return 0


if __name__ == '__main__':
    sys.exit(main())
