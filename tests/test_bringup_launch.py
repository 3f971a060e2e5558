"""The launch file and batwing-run describe the same graph with the same installed YAML files.

launch/launch_ros are not installed here, so the launch file is compiled and its syntax tree
inspected (never imported); batwing-run's node list and parameter files are checked against
the installed workspace, and every parameter file is one rcl can load (ROS params-file form).
"""

from __future__ import annotations

import ast
from pathlib import Path
import subprocess
import sys

import pytest
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from batwing_testing import executable, share  # noqa: E402

LAUNCH = share('batwing_bringup') / 'launch' / 'batwing.launch.py'


def test_launch_file_compiles_and_uses_only_launch_and_batwing_bringup() -> None:
    src = LAUNCH.read_text()
    tree = ast.parse(src, str(LAUNCH))
    compile(tree, str(LAUNCH), 'exec')
    modules = {n.module.split('.')[0] for n in ast.walk(tree)
               if isinstance(n, ast.ImportFrom) and n.module}
    modules |= {a.name.split('.')[0] for n in ast.walk(tree) if isinstance(n, ast.Import)
                for a in n.names}
    assert modules <= {'launch', 'launch_ros', 'batwing_bringup'}, modules
    funcs = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert 'generate_launch_description' in funcs
    # the nodes and their files come from the main job's own configuration and lookup
    assert 'JobConfig.load' in src and 'find_params_file' in src
    args = {n.args[0].value for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert {'port', 'bag', 'record', 'use_sim'} <= args


def test_main_job_nodes_are_installed_with_their_params_files() -> None:
    from batwing_bringup.main_job import JobConfig, find_params_file
    job = JobConfig.load(None)
    names = [n.name for n in job.nodes]
    assert names == ['recorder_node', 'driver_node', 'sim_node', 'analysis_node',
                     'flap_profile']
    for spec in job.nodes:
        assert executable(spec.package, spec.executable).is_file()
        path = job.config_file if spec.name == 'flap_profile' else \
            find_params_file(spec.package, spec.name)
        assert path is not None and path.is_file(), f'no params file for {spec.name}'
        doc = yaml.safe_load(path.read_text())
        assert 'ros__parameters' in doc[spec.name], path


@pytest.mark.ros
def test_main_job_yaml_loads_as_a_params_file(tmp_path) -> None:
    """rcl parses main_job.yaml (with its batwing_run section) for flap_profile."""
    code = ('import rclpy, sys\n'
            'rclpy.init(args=["x", "--ros-args", "--params-file", sys.argv[1]])\n'
            'from rclpy.node import Node\n'
            'n = Node("flap_profile", automatically_declare_parameters_from_overrides=True)\n'
            'print(n.get_parameter("frequency_hz").value)\n')
    out = subprocess.run([sys.executable, '-c', code, str(share('batwing_bringup') / 'config'
                                                          / 'main_job.yaml')],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert '2.5' in out.stdout


def test_bad_arguments_are_refused() -> None:
    exe = executable('batwing_bringup', 'batwing-run')
    out = subprocess.run([str(exe), '--duration', '-3'], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and '--duration must be > 0' in out.stderr
    out = subprocess.run([str(exe), '--skip', 'nope_node'], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 1 and "--skip ['nope_node']" in out.stderr
