"""Fixtures shared by every test of the workspace (package unit tests and tests/)."""

from __future__ import annotations

import os

from batwing_testing import NodeProcess, new_domain_id, ros_env   # pytest.ini: pythonpath
import pytest


@pytest.fixture
def domain_id() -> int:
    """A ROS_DOMAIN_ID of this test's own (batwing_testing.new_domain_id)."""
    return new_domain_id()


@pytest.fixture
def node_env(domain_id: int) -> dict[str, str]:
    """Environment for this test's child processes: its domain, LOCALHOST discovery."""
    return ros_env(domain_id)


@pytest.fixture
def start_node(node_env, tmp_path):
    """Start installed executables as processes; all are stopped (SIGINT, then SIGKILL) after."""
    started: list[NodeProcess] = []

    def start(package: str, name: str, *args: str, params: dict | None = None,
              ros_args: tuple[str, ...] = (), env: dict[str, str] | None = None) -> NodeProcess:
        proc = NodeProcess(package, name, env or node_env, tmp_path / 'logs', args=args,
                           ros_args=ros_args, params=params)
        started.append(proc)
        return proc

    yield start
    for proc in started:
        proc.__exit__(None, None, None)


@pytest.fixture
def rclpy_node(domain_id: int):
    """An rclpy node in the test process, on the test's domain, in a context of its own."""
    import rclpy
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=domain_id)
    node = rclpy.create_node(f'test_probe_{os.getpid()}', context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def _module_is_slow(item: pytest.Item) -> bool:
    marks = getattr(getattr(item, 'module', None), 'pytestmark', [])
    return any(m.name == 'slow' for m in (marks if isinstance(marks, list) else [marks]))


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The files marked slow as a whole (the whole-graph and process files of tests/) first,
    then the files with the most slow tests (fits, orbit searches), then the rest, each in its
    usual order otherwise: on pytest-xdist's workers (``--dist loadfile``, a file at a time,
    handed out in this order) the long files start early and the short ones fill in at the
    end, instead of a worker left alone with the last long file."""
    slow_in: dict[str, int] = {}
    for item in items:
        key = str(item.path)
        slow_in[key] = slow_in.get(key, 0) + (item.get_closest_marker('slow') is not None)
    items.sort(key=lambda item: (not _module_is_slow(item), -slow_in[str(item.path)]))
