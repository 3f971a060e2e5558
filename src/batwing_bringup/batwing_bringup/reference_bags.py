"""batwing-make-reference-bags: regenerate the reference recordings of bags/ (bags/README.md).

For each bag of bags/reference.yaml: ``batwing-run --frequency F --duration D`` into a temporary
directory (hardware-free rig, twin, analysis, recorder), then the bag replaces bags/<name>.
Needs the built workspace (``source scripts/env.sh``).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile
from typing import Sequence

import yaml

from batwing_bringup.main_job import find_executable


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='batwing-make-reference-bags',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--bags-dir', type=Path,
                    default=Path(os.environ.get('BATWING_ROOT', '.')) / 'bags')
    ap.add_argument('--only', nargs='+', default=None, help='names of the bags to remake')
    args = ap.parse_args(argv)
    spec_path = args.bags_dir / 'reference.yaml'
    spec = yaml.safe_load(spec_path.read_text())
    run = find_executable('batwing_bringup', 'batwing-run')
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', '59')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    for name, bag in spec['bags'].items():
        if args.only and name not in args.only:
            continue
        with tempfile.TemporaryDirectory(prefix=f'bw_{name}_') as tmp:
            cmd = [str(run), '--duration', str(spec['duration_s']), '--frequency',
                   str(bag['frequency_hz']), '--out', tmp, '--no-report', '--quiet']
            if spec.get('exclude_regex'):
                cmd += ['--record-exclude', spec['exclude_regex']]
            print(f'{name}: {" ".join(cmd[1:])}', flush=True)
            out = subprocess.run(cmd, env=env, text=True, capture_output=True)
            print(out.stdout[-1500:], flush=True)
            if out.returncode != 0:
                print(out.stderr[-2000:], file=sys.stderr)
                return out.returncode
            (run_dir,) = [p for p in Path(tmp).iterdir() if p.is_dir()]
            dest = args.bags_dir / name
            if dest.exists():
                shutil.rmtree(dest)
            shutil.copytree(run_dir / 'bag', dest)
        size = sum(f.stat().st_size for f in dest.iterdir())
        print(f'{name}: {dest} ({size / 1e6:.2f} MB)', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
