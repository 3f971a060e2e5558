"""SIGINT and SIGTERM stop a node in every clock mode (issue #10, item 7), as real processes.

With ``use_sim_time:=true`` and no /clock (the README's replay recipe once the player has
finished) ROS time stands still: every timer of the node is then on a clock that never
advances, the executor waits in ``rcl_wait`` without a timeout, and the signal handler (Python
runs it between bytecodes only) never ran. sim_node's publisher thread also slept on that
clock. Each node, on ROS time with and without use_sim_time, is first shown to be spinning
(its parameter service answers with the use_sim_time asked for), then signalled; it must exit
with status 0 within the contract's 2 s (CONTRIBUTING.md). driver_node refuses use_sim_time
(it stamps from the device clock) and player_node publishes /clock itself: not here.
"""

from __future__ import annotations

import signal
import subprocess
import time

from batwing_common.topics import full
from batwing_testing import wait_until
import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STOP_DEADLINE_S = 2.0   # CONTRIBUTING.md: SIGINT/SIGTERM exit 0 within 2 s

NODES = {   # node name: (package, executable, extra parameters)
    'sim_node': ('batwing_sim', 'sim_node', {}),
    'analysis_node': ('batwing_analysis', 'analysis_node', {}),
    'recorder_node': ('batwing_bringup', 'recorder_node', {'output': '{tmp}/bag'}),
    'flap_profile': ('batwing_bringup', 'flap_profile', {}),
}


def _use_sim_time(probe, node: str) -> bool | None:
    """use_sim_time as the node's parameter service answers it (None: no answer)."""
    from rcl_interfaces.srv import GetParameters
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    # in the namespace start_node gives every node
    client = probe.create_client(GetParameters, full(f'{node}/get_parameters'))
    try:
        if not client.wait_for_service(timeout_sec=0.5):
            return None
        future = client.call_async(GetParameters.Request(names=['use_sim_time']))
        executor = SingleThreadedExecutor(context=probe.context)
        rclpy.spin_until_future_complete(probe, future, executor=executor, timeout_sec=1.0)
        executor.shutdown()
        if not future.done() or future.result() is None:
            return None
        return future.result().values[0].bool_value
    finally:
        probe.destroy_client(client)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
@pytest.mark.parametrize('sim_time', [True, False], ids=['sim_time_no_clock', 'system_time'])
@pytest.mark.parametrize('node', list(NODES))
def test_stops_in_every_clock_mode(start_node, rclpy_node, tmp_path, node, sim_time, sig):
    package, exe, extra = NODES[node]
    params = {k: v.format(tmp=tmp_path) for k, v in extra.items()}
    proc = start_node(package, exe, params={'use_sim_time': sim_time, **params})
    # the executor spins (a service is answered) in the clock mode asked for
    wait_until(lambda: not proc.alive() or _use_sim_time(rclpy_node, node) is sim_time, 30.0,
               what=f'{node} answering its parameter service')
    assert proc.alive(), proc.output()[-2000:]
    t0 = time.monotonic()
    try:
        code = proc.stop(sig, timeout_s=STOP_DEADLINE_S)
    except subprocess.TimeoutExpired:
        pytest.fail(f'{node} ignored {sig.name} for {STOP_DEADLINE_S} s (use_sim_time '
                    f'{sim_time}, no /clock):\n{proc.output()[-2000:]}')
    assert code == 0, proc.output()[-2000:]
    assert time.monotonic() - t0 < STOP_DEADLINE_S
    assert 'Traceback' not in proc.output() and 'terminate called' not in proc.output()
