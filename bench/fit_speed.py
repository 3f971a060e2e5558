"""How long batwing-fit takes on a ~60 s identification bag, against one nominal twin run of it.

The record: the installed identification profile (batwing_bringup config/profiles/
identification.yaml) flown on the virtual rig's plant library (batwing_fit.record.simulate,
the default truth), or ``--bag BAG`` (then its reading is timed too). Timed, in this process,
after numba's kernels are loaded (batwing_sim.fast.warm_up):

* ``fit_s``: batwing_fit.fit.fit with the default parameter set, a cold orbit cache (with
  its orbit choice, issue #22 section 2; ``--no-orbit-choice``: every window on the dwell
  path's run, the fit before it; ``orbit_searches``: the orbit finder's runs);
* ``twin_run_s`` (the baseline): one batwing_sim.twin.Twin with the nominal parameters, given
  the record's flap commands at their times and advanced to every current sample's time, as
  sim_node runs it over the same bag;

and both CPU times (the machine is shared: wall times are noisy, CPU times less so). Last line:
one JSON object.

    python bench/fit_speed.py [--bag BAG] [--repeat 1] [--no-orbit-choice]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import time


def identification_record():
    import yaml

    from batwing_bringup.main_job import find_share
    from batwing_fit import record
    path = find_share('batwing_bringup') / 'config' / 'profiles' / 'identification.yaml'
    from batwing_common.params_file import node_parameters
    p = node_parameters(yaml.safe_load(path.read_text()), 'flap_profile')
    cmds = [record.Command(t + 0.0, True, f, r)
            for t, f, r in zip(p['t_s'], p['frequency_hz'], p['ramp_s'])]
    cmds.append(record.Command(p['stop_after_s'], False, 0.0, p['stop_ramp_s']))
    length = p['stop_after_s'] + p['stop_ramp_s'] + 2.0
    return record.simulate(cmds, length)


def twin_run(rec) -> float:
    """One nominal twin over the record's commands and sample times [s wall]."""
    from batwing_sim.params import load_params
    from batwing_sim.twin import Twin
    from batwing_fit.fit import _dedupe
    t0 = time.perf_counter()
    tw = Twin(load_params(), t0_s=float(rec.t_s[0]))
    cmds = [c for c in _dedupe(rec.commands) if c.t_s >= rec.t_s[0]]
    k = 0
    for t in rec.t_s:
        while k < len(cmds) and cmds[k].t_s <= t:
            c = cmds[k]
            tw.command(c.enable, c.frequency_hz, c.ramp_s, max(c.t_s, tw.time_s))
            k += 1
        tw.advance_to(float(t))
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--bag', default='', help='a rig bag (default: a simulated record)')
    ap.add_argument('--repeat', type=int, default=1)
    ap.add_argument('--no-orbit-choice', action='store_true',
                    help='every window on the dwell path\'s run (the fit before #22 §2)')
    args = ap.parse_args()
    from batwing_sim import fast
    from batwing_fit import fit
    from batwing_fit.record import read_rig_bag
    from batwing_fit.twin_model import TwinModel
    fast.warm_up()
    read_s = None
    if args.bag:
        t0 = time.perf_counter()
        rec = read_rig_bag(args.bag)
        read_s = time.perf_counter() - t0
    else:
        rec = identification_record()
    fits, cpus, twins, twin_cpus = [], [], [], []
    res = None
    for _ in range(args.repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        model = TwinModel()
        res = fit.fit(rec, model=model, choose_orbits=not args.no_orbit_choice)
        fits.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        c0 = time.process_time()
        twins.append(twin_run(rec))
        twin_cpus.append(time.process_time() - c0)
    out = {
        'record': args.bag or 'simulated identification profile (default truth)',
        'record_s': round(rec.duration_s, 2), 'samples': int(rec.t_s.size),
        'windows_hz': [w['frequency_hz'] for w in res.per_window],
        'read_bag_s': None if read_s is None else round(read_s, 3),
        'fit_s': round(min(fits), 3), 'fit_cpu_s': round(min(cpus), 3),
        'twin_run_s': round(min(twins), 3), 'twin_run_cpu_s': round(min(twin_cpus), 3),
        'fit_over_twin_run': round(min(fits) / min(twins), 3),
        'fit_evaluations': res.iterations,
        'orbit_choice': not args.no_orbit_choice, 'orbit_searches': model.orbit_searches,
        'off_path_hz': res.orbit_choice['off_path_hz'],
        'residual_rms_a': {'nominal': round(res.residual_nominal_a, 5),
                           'fitted': round(res.residual_fitted_a, 5)},
        'load_avg_1min': round(os.getloadavg()[0], 2),
        'target': 'fit_s < 60',
        'bench': Path(__file__).name,
    }
    print(json.dumps(out))


if __name__ == '__main__':
    main()
