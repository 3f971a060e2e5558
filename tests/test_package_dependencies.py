"""Every package's package.xml declares what its Python code imports (issue #11): what
`rosdep install` and a Jazzy `colcon build` need to know, checked from the code itself."""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

SRC = Path(__file__).resolve().parents[1] / 'src'
# top-level module -> rosdep key (ROS packages by their own name; Python libraries by their
# rosdep key, or the pip key where rosdep has none)
ROSDEP = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'sympy': 'python3-sympy', 'numba': 'python3-numba',
    'serial': 'python3-serial', 'pytest': 'python3-pytest', 'rosbags': 'python3-rosbags-pip',
    'mcap': 'python3-mcap-pip', 'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'foxglove': 'python3-foxglove-sdk-pip', 'dask': 'python3-dask',
    'distributed': 'python3-distributed', 'optuna': 'python3-optuna-pip',
    'tqdm': 'python3-tqdm', 'ruamel': 'python3-ruamel.yaml', 'plotly': 'python3-plotly',
    'llvmlite': 'python3-llvmlite',
}
PACKAGES = sorted(p.parent for p in SRC.glob('*/package.xml')
                  if (p.parent / 'setup.py').exists())


def declared(package: Path, test: bool) -> set[str]:
    root = ET.parse(package / 'package.xml').getroot()
    tags = ('depend', 'exec_depend') + (('test_depend',) if test else ())
    return {el.text.strip() for tag in tags for el in root.iter(tag)}


def imports(files: list[Path]) -> set[str]:
    found: set[str] = set()
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            if isinstance(node, ast.Import):
                found |= {a.name.split('.')[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {'__future__'}


@pytest.mark.parametrize('package', PACKAGES, ids=[p.name for p in PACKAGES])
def test_package_xml_declares_every_import(package: Path) -> None:
    for test in (False, True):
        files = sorted((package / ('test' if test else package.name)).rglob('*.py'))
        if not test:
            files += sorted((package / 'launch').glob('*.py'))
        needed = {ROSDEP.get(m, m) for m in imports(files)} - {package.name, 'batwing_testing'}
        missing = needed - declared(package, test)
        assert not missing, f'{package.name}/package.xml lacks {sorted(missing)} ' \
                            f'({"test" if test else "run"} imports)'


#: what the driver of a real board must not pull in (issue #11): the twin, the analysis, the
#: hardware-free rig, and what they bring (numba's JIT, sympy, matplotlib)
DRIVER_NEVER = ('batwing_sim', 'batwing_analysis', 'batwing_rig', 'batwing_fit',
                'batwing_bringup', 'numba', 'sympy', 'matplotlib')
#: what loading the driver's modules must not import, although the driver may use it later:
#: scipy (~1 s of CPU at every start of driver_node; its low-pass is designed in numpy,
#: batwing_common.filters)
DRIVER_NOT_AT_START = ('scipy',)


@pytest.mark.slow
def test_driver_imports_nothing_of_the_twin_the_analysis_or_the_rig() -> None:
    """batwing_driver's code, every import (also those inside functions), and what importing
    its modules loads: none of DRIVER_NEVER (it starts batwing-fake-rig as a process), nor of
    DRIVER_NOT_AT_START."""
    pkg = SRC / 'batwing_driver' / 'batwing_driver'
    files = sorted(pkg.rglob('*.py'))
    found = {m: sorted(str(f.relative_to(SRC)) for f in files if m in imports([f]))
             for m in DRIVER_NEVER}
    assert not {m: f for m, f in found.items() if f}, found
    modules = sorted(f'batwing_driver.{f.stem}' for f in files if f.stem != '__init__')
    code = ('import importlib, sys\n'
            f'for m in {modules!r}: importlib.import_module(m)\n'
            'print(sorted({m.split(".")[0] for m in sys.modules} & '
            f'{set(DRIVER_NEVER + DRIVER_NOT_AT_START)!r}))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == '[]', out.stdout


@pytest.mark.slow
def test_no_private_module_of_another_package_is_imported() -> None:
    """No ``scipy.signal._sosfilt``-like imports: other packages' private modules change
    without notice (issue #11)."""
    bad = []
    for f in sorted(SRC.glob('*/*/**/*.py')):
        for node in ast.walk(ast.parse(f.read_text(), str(f))):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module and \
                node.level == 0 else []
            for name in names:
                parts = name.split('.')
                if not parts[0].startswith('batwing') and any(p.startswith('_')
                                                              for p in parts[1:]):
                    bad.append(f'{f.relative_to(SRC)}: {name}')
    assert not bad, bad


@pytest.mark.slow
def test_no_private_name_of_another_batwing_package_is_used() -> None:
    """No ``bagio._check_path`` across packages (issue #27): what one package uses of another
    is public (a private name may change with its module). Checked: ``from batwing_x.m import
    _name`` and ``m._name`` where ``m`` was imported from another batwing package."""
    bad = []
    for f in sorted(SRC.glob('*/*/**/*.py')):
        own = f.relative_to(SRC).parts[0]
        tree = ast.parse(f.read_text(), str(f))
        foreign: set[str] = set()      # local names bound to another batwing package's module
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                top = node.module.split('.')[0]
                if top.startswith('batwing') and top != own:
                    for a in node.names:
                        if a.name.startswith('_') and not a.name.startswith('__'):
                            bad.append(f'{f.relative_to(SRC)}:{node.lineno}: {node.module}.'
                                       f'{a.name}')
                        foreign.add(a.asname or a.name)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    top = a.name.split('.')[0]
                    if top.startswith('batwing') and top != own:
                        foreign.add(a.asname or top)
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                    and node.value.id in foreign and node.attr.startswith('_') \
                    and not node.attr.startswith('__'):
                bad.append(f'{f.relative_to(SRC)}:{node.lineno}: {node.value.id}.{node.attr}')
    assert not bad, bad
