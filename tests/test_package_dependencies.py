"""Every package's package.xml declares what its Python code imports (issue #11): what
`rosdep install` and a Jazzy `colcon build` need to know, checked from the code itself."""

from __future__ import annotations

import ast
from pathlib import Path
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
    'tqdm': 'python3-tqdm', 'ruamel': 'python3-ruamel.yaml',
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
