"""foxglove_node as a real process, read by the client code Foxglove itself uses.

A probe node of the test process publishes MotorCurrents and JointState with values that encode
their sequence number; foxglove_node serves them over the Foxglove WebSocket protocol; a Node.js
script (tests/foxglove_client/client.mjs: @foxglove/ws-protocol's FoxgloveClient, the schema
parsed by @foxglove/rosmsg, messages decoded by @foxglove/rosmsg2-serialization, all from the npm
registry, installed by scripts/bootstrap.sh --clients) lists the channels, subscribes and decodes;
the test compares every decoded value with what was published.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
import shutil
import subprocess
import threading

import pytest

from batwing_testing import Pacer, wait_until
from batwing_common.topics import MOTOR_CURRENTS, SIM_JOINT_STATES, full

pytestmark = pytest.mark.ros

CLIENT_DIR = Path(__file__).resolve().parent / 'foxglove_client'
NODE = shutil.which('node')


def _client_missing() -> str | None:
    if NODE is None:
        return 'Node.js (node) is not installed'
    if not (CLIENT_DIR / 'node_modules' / '@foxglove' / 'ws-protocol').is_dir():
        return ('the npm client packages are not installed: scripts/bootstrap.sh --clients '
                f'(npm ci in {CLIENT_DIR})')
    return None


class Publisher:
    """MotorCurrents and JointState at ~200 Hz, each message's values derived from its seq."""

    def __init__(self, node) -> None:
        from batwing_common.qos import SAMPLES
        from batwing_msgs.msg import MotorCurrents
        from sensor_msgs.msg import JointState
        self._node = node
        self._mc = node.create_publisher(MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
        self._js = node.create_publisher(JointState, full(SIM_JOINT_STATES), SAMPLES)
        self._MotorCurrents, self._JointState = MotorCurrents, JointState
        self.seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def currents(seq: int) -> dict[str, float]:
        return {'upstroke_raw_a': 0.001 * seq, 'downstroke_raw_a': -0.5 - 0.002 * seq,
                'motor_duty': 0.25, 'flap_phase_rad': (0.01 * seq) % (2 * math.pi)}

    @staticmethod
    def joints(seq: int) -> list[float]:
        return [0.1 * seq, -0.2, 0.3 + seq * 1e-4, math.pi]

    def _run(self) -> None:
        pace = Pacer(200.0)
        while not self._stop.is_set():
            seq = self.seq
            mc = self._MotorCurrents(seq=seq, device_time_s=seq / 200.0, **self.currents(seq))
            mc.source = mc.SOURCE_RIG
            mc.header.stamp.sec, mc.header.stamp.nanosec = seq, 1000 * seq
            self._mc.publish(mc)
            js = self._JointState(name=['q1', 'q2', 'q3', 'q4'], position=self.joints(seq))
            js.header.stamp.sec = seq
            self._js.publish(js)
            self.seq = seq + 1
            pace.tick()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


@pytest.mark.slow
def test_foxglove_client_decodes_what_was_published(rclpy_node, start_node, tmp_path):
    missing = _client_missing()
    if missing:
        pytest.skip(missing)
    publisher = Publisher(rclpy_node)
    publisher.start()
    try:
        fox = start_node('batwing_bringup', 'foxglove_node', params={'port': 0})
        url = fox.wait_for_output(r'server at (ws://127\.0\.0\.1:\d+)', 20.0).group(1)
        fox.wait_for_output(r'serving /batwing/sim/joint_states', 20.0)
        fox.wait_for_output(r'serving /batwing/motor_currents', 20.0)
        topics = [full(MOTOR_CURRENTS), full(SIM_JOINT_STATES), '/robot_description']
        run = subprocess.run([NODE, str(CLIENT_DIR / 'client.mjs'), url, '1', '30', *topics],
                             capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, f'client failed: {run.stderr}\n{fox.output()[-2000:]}'
        lines = [json.loads(line) for line in run.stdout.splitlines()]
        # then many messages of the two streams
        run = subprocess.run([NODE, str(CLIENT_DIR / 'client.mjs'), url, '50', '30',
                              *topics[:2]], capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, f'client failed: {run.stderr}\n{fox.output()[-2000:]}'
        lines += [json.loads(line) for line in run.stdout.splitlines()]
    finally:
        publisher.stop()

    channels = {c['topic']: c for c in lines[0]['channels']}
    assert channels[full(MOTOR_CURRENTS)]['schemaName'] == 'batwing_msgs/msg/MotorCurrents'
    assert channels[full(SIM_JOINT_STATES)]['schemaName'] == 'sensor_msgs/msg/JointState'
    assert channels['/robot_description']['schemaName'] == 'std_msgs/msg/String'
    for c in channels.values():
        assert (c['schemaEncoding'], c['encoding']) == ('ros2msg', 'cdr'), c

    got: dict[str, list[dict]] = {}
    for line in lines:
        if 'topic' in line:
            got.setdefault(line['topic'], []).append(line['message'])
    assert '<robot' in got['/robot_description'][0]['data']
    assert len(got[full(MOTOR_CURRENTS)]) == 51
    assert len(got[full(SIM_JOINT_STATES)]) == 51
    for msg in got[full(MOTOR_CURRENTS)]:
        seq = msg['seq']
        assert msg['source'] == 'rig' and msg['header']['frame_id'] == ''
        assert msg['header']['stamp'] == {'sec': seq, 'nanosec': 1000 * seq}
        assert msg['device_time_s'] == pytest.approx(seq / 200.0, abs=0, rel=1e-15)
        for key, value in Publisher.currents(seq).items():
            assert msg[key] == pytest.approx(value, rel=1e-6, abs=1e-7), (key, seq)
    seqs = []
    for msg in got[full(SIM_JOINT_STATES)]:
        seq = msg['header']['stamp']['sec']
        seqs.append(seq)
        assert msg['name'] == ['q1', 'q2', 'q3', 'q4']
        assert msg['position'] == pytest.approx(Publisher.joints(seq), rel=1e-15)
    tail = seqs[1:]  # the second client's 50: consecutive, none lost between them
    assert tail == list(range(tail[0], tail[0] + 50))


@pytest.mark.slow
def test_foxglove_node_refuses_a_busy_port(start_node):
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        fox = start_node('batwing_bringup', 'foxglove_node', params={'port': port})
        wait_until(lambda: not fox.alive(), 20.0, what='foxglove_node to exit')
    assert fox.proc.returncode == 2
    out = fox.output()
    assert "'port'" in out or 'port' in out
    assert str(port) in out and 'Traceback' not in out
