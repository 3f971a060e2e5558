"""The launch file and batwing-run describe the same graph with the same installed YAML files.

launch/launch_ros are not installed here, so the launch file is compiled and its syntax tree
inspected (never imported); batwing-run's node list and parameter files are checked against
the installed workspace, and every parameter file is one rcl can load (ROS params-file form).
"""

from __future__ import annotations

import ast
import subprocess
import sys

import pytest
import yaml

from batwing_testing import executable, share
from batwing_common import topics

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
    assert {'port', 'bag', 'record', 'use_sim', 'profile'} <= args


class _Stub:
    """Stands in for a launch / launch_ros class: keeps its arguments."""

    def __init__(self, *args, **kwargs) -> None:
        self.args, self.kwargs = args, kwargs


class _Emit(_Stub):
    """EmitEvent: not a node."""


class _LaunchConfiguration(_Stub):
    def perform(self, context: dict[str, str]) -> str:
        return context[self.args[0]]


def _launch_nodes(monkeypatch, **overrides: str) -> list[dict]:
    """Run the launch file's own code against stand-ins of the launch API (launch is not
    installed here): the Node actions it returns for the given launch arguments."""
    import importlib.util
    import types
    mods = {'launch': {'LaunchDescription': _Stub},
            'launch.actions': {'DeclareLaunchArgument': _Stub, 'OpaqueFunction': _Stub,
                               'EmitEvent': _Emit, 'RegisterEventHandler': _Stub},
            'launch.substitutions': {'LaunchConfiguration': _LaunchConfiguration},
            'launch_ros': {}, 'launch_ros.actions': {'Node': _Stub, 'LifecycleNode': _Stub},
            'launch_ros.event_handlers': {'OnStateTransition': _Stub},
            'launch_ros.events': {}, 'launch_ros.events.lifecycle': {'ChangeState': _Stub}}
    for name, attrs in mods.items():
        mod = types.ModuleType(name)
        mod.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location('batwing_launch_under_test', LAUNCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description().args[0]
    context = {e.args[0]: e.kwargs['default_value'] for e in entities if 'default_value'
               in e.kwargs}
    unknown = set(overrides) - set(context)
    assert not unknown, f'no launch arguments {unknown}'
    context.update(overrides)
    opaque = [e for e in entities if 'function' in e.kwargs]
    assert len(opaque) == 1
    return [node.kwargs for node in opaque[0].kwargs['function'](context)
            if not isinstance(node, _Emit)]


def test_launch_starts_flap_profile_only_when_asked(monkeypatch) -> None:
    default = _launch_nodes(monkeypatch)
    assert [n['executable'] for n in default] == ['recorder_node', 'driver_node', 'sim_node',
                                                  'analysis_node']
    asked = _launch_nodes(monkeypatch, profile='true')
    assert [n['executable'] for n in asked][-1] == 'flap_profile'
    waited = [p for p in asked[-1]['parameters'] if isinstance(p, dict)]
    # recording: the first step waits for the recorder too (the bag has the flap's start)
    assert waited == [{'wait_for_nodes': ['driver_node', 'sim_node']},
                      {'wait_for_recorder': 'recorder_node'}]
    unrecorded = _launch_nodes(monkeypatch, profile='true', record='false')[-1]['parameters']
    assert [p for p in unrecorded if isinstance(p, dict)] == \
        [{'wait_for_nodes': ['driver_node', 'sim_node']}]
    assert [n['executable'] for n in _launch_nodes(monkeypatch, profile='true', use_sim='false',
                                                   record='false')] == \
        ['driver_node', 'analysis_node', 'flap_profile']


def test_launch_passes_the_port_and_gives_no_node_a_name_remap(monkeypatch) -> None:
    """name= becomes a __node:= remap that renames every node of a process: recorder_node's
    drain node would show up as a second /recorder_node (issue 10, item 13)."""
    nodes = _launch_nodes(monkeypatch, port='/dev/ttyACM0', profile='true')
    # driver_node (a launch_ros LifecycleNode, which needs its name) has one node
    assert all('name' not in n for n in nodes if n['executable'] != 'driver_node')
    driver = next(n for n in nodes if n['executable'] == 'driver_node')
    assert {'port': '/dev/ttyACM0'} in driver['parameters']
    assert driver['name'] == 'driver_node' and {'autostart': False} in driver['parameters']


def test_main_job_nodes_are_installed_with_their_params_files() -> None:
    from batwing_bringup.graph import JobConfig, find_params_file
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
        from batwing_common.params_file import section_key
        assert section_key(doc, spec.name) == f'/**/{spec.name}', path   # any namespace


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


def test_launch_starts_the_viewer_only_when_asked(monkeypatch) -> None:
    assert not {'foxglove_node', 'wing_tf_node'} & {
        n['executable'] for n in _launch_nodes(monkeypatch)}
    nodes = _launch_nodes(monkeypatch, viewer='true', profile='true')
    names = [n['executable'] for n in nodes]
    assert names[-3:] == ['wing_tf_node', 'foxglove_node', 'flap_profile']
    fox = nodes[names.index('foxglove_node')]
    assert any(str(p).endswith('config/foxglove.yaml') for p in fox['parameters'])


def test_remote_driver_leaves_the_driver_out_and_the_profile_waits_for_it(tmp_path) -> None:
    from batwing_bringup.main_job import _plan, parse_args
    args = parse_args(['--remote-driver', '--out', str(tmp_path), '--domain', '7'])
    cfg, children, _ = _plan(args)
    names = [c.spec.name for c in children]
    assert 'driver_node' not in names and 'sim_node' in names
    profile = next(c for c in children if c.spec.name == 'flap_profile').cmd
    assert 'wait_for_nodes:=[driver_node,sim_node]' in profile
    assert 'wait_for_rig_link:=false' not in profile
    # the workstation records: the first step waits for its recorder (the bag has the flap)
    assert 'wait_for_recorder:=recorder_node' in profile
    local = _plan(parse_args(['--skip', 'driver_node', '--out', str(tmp_path), '--domain', '7']))
    assert 'wait_for_rig_link:=false' in next(
        c for c in local[1] if c.spec.name == 'flap_profile').cmd
    unrecorded = _plan(parse_args(['--skip', 'recorder_node', '--out', str(tmp_path),
                                   '--domain', '7']))
    assert not any('wait_for_recorder' in a for a in next(
        c for c in unrecorded[1] if c.spec.name == 'flap_profile').cmd)


def test_launch_and_main_job_put_every_node_in_the_batwing_namespace(monkeypatch,
                                                                   tmp_path) -> None:
    """One namespace, batwing_common.topics.NAMESPACE through graph.NAMESPACE, for both (the
    nodes' topic names are relative): the launch file's Node actions and batwing-run's command
    lines, viewer included."""
    import batwing_testing
    from batwing_bringup.graph import NAMESPACE, NAMESPACE_ARGS
    from batwing_bringup.main_job import _plan, parse_args
    assert (NAMESPACE, NAMESPACE_ARGS) == (topics.NAMESPACE, topics.NAMESPACE_ARGS)
    assert (batwing_testing.NAMESPACE, batwing_testing.NAMESPACE_ARGS) == \
        (NAMESPACE, NAMESPACE_ARGS)
    nodes = _launch_nodes(monkeypatch, viewer='true', profile='true')
    assert len(nodes) == 7 and {n['namespace'] for n in nodes} == {NAMESPACE}
    _, children, _ = _plan(parse_args(['--viewer', '--out', str(tmp_path), '--domain', '7']))
    assert len(children) == 7
    for c in children:
        i = c.cmd.index('--ros-args')
        assert c.cmd[i + 1:i + 3] == list(NAMESPACE_ARGS), c.cmd
