"""sim_node as a real process: steps it cannot keep stable, divergence, falling behind.

Issue #10 item 8: dt_s 0.05 with a 10 Hz flap gave a wrist at 15.7 rad with /diagnostics OK,
and dt_s 1e-6 fell to ~0 msg/s with status OK.
"""

from __future__ import annotations

import threading

from batwing_common import limits
from batwing_testing import GraphProbe, wait_until
import pytest

from batwing_sim.monitor import half_span_m
from batwing_sim.params import load_params
from batwing_common.topics import SIM_JOINT_STATES, full

pytestmark = [pytest.mark.ros, pytest.mark.slow]

OK, WARN, ERROR = 0, 1, 2


class SimProbe(GraphProbe):
    """Every /diagnostics status of the twin (level, message, values) and every joint state."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, 'sim_fault_probe')
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from batwing_common.qos import SAMPLES
        self.statuses: list[tuple[int, str, dict[str, str]]] = []
        self.joints: list[tuple[float, ...]] = []
        self._mutex = threading.Lock()
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.node.create_subscription(JointState, full(SIM_JOINT_STATES),
                                      self._on_joints, SAMPLES)
        self.spin_in_thread()

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if st.name == 'sim_node: twin':
                with self._mutex:
                    self.statuses.append((st.level[0], st.message,
                                          {kv.key: kv.value for kv in st.values}))

    def _on_joints(self, msg) -> None:
        with self._mutex:
            self.joints.append(tuple(msg.position))

    def levels(self) -> list[int]:
        with self._mutex:
            return [s[0] for s in self.statuses]

    def first(self, level: int):
        with self._mutex:
            return next((s for s in self.statuses if s[0] == level), None)


@pytest.fixture
def probe(domain_id):
    pr = SimProbe(domain_id)
    yield pr
    pr.close()


def test_a_step_unstable_up_to_max_frequency_is_refused(start_node):
    proc = start_node('batwing_sim', 'sim_node', params={'dt_s': 0.05})
    wait_until(lambda: not proc.alive(), 30.0, what='sim_node to exit')
    assert proc.proc.returncode == 2, proc.output()[-2000:]
    lines = [x for x in proc.output().splitlines() if 'dt_s' in x]
    assert len(lines) == 1, proc.output()[-2000:]
    assert "'dt_s': value 0.05" in lines[0] and '[1e-06, 0.0025]' in lines[0], lines[0]
    assert f'max_frequency_hz {limits.MAX_FREQUENCY_HZ} Hz' in lines[0], lines[0]


def test_divergence_is_an_error_and_restarts_the_twin_from_rest(start_node, probe):
    # with Table I's printed c_v = 0 the wing winds round the joints within a second of a
    # 10 Hz flap (MODEL.md): it folds through zero span, where the model ends
    # (10 Hz is over the rig firmware's limit, the default max_frequency_hz, and a 10 ms ramp
    # is over the driver's max_ramp_rate_hz_per_s, which the twin applies too: both raised here)
    proc = start_node('batwing_sim', 'sim_node', params={'joint_damping_n_m_s': 0.0,
                                                         'max_frequency_hz': 10.0,
                                                         'max_ramp_rate_hz_per_s': 1000.0})
    wait_until(lambda: probe.levels() or not proc.alive(), 30.0, what='sim_node diagnostics')
    probe.command(True, 10.0, 0.01)
    wait_until(lambda: probe.first(ERROR) or not proc.alive(), 30.0, what='an ERROR status')
    assert proc.alive(), proc.output()[-2000:]
    level, message, values = probe.first(ERROR)
    assert 'zero span' in message and 'restarted from rest' in message, message
    count = int(values['divergences'])
    assert count >= 1
    # restarted from rest and the command resumed once; it diverges again and is dropped:
    # the twin rests, the count stays (a lag WARN of this loaded machine may follow: not
    # asserted either way)
    wait_until(lambda: 'is not resumed' in proc.output(), 30.0, what='the command dropped')
    count = int(probe.statuses[-1][2]['divergences'])
    n = len(probe.levels())
    wait_until(lambda: len(probe.levels()) > n + 1, 20.0, what='two more statuses')
    level, message, values = probe.statuses[-1]
    assert 'zero span' not in message and values['frequency_hz'] == '0.0000', (level, message)
    assert int(values['divergences']) == count
    assert 'restarted from rest' in proc.output()
    # nothing beyond zero span was published
    p = load_params()
    with probe._mutex:
        joints = list(probe.joints)
    assert len(joints) > 100
    assert min(half_span_m(p, q) for q in joints) > 0.0


def test_falling_behind_the_clock_warns_then_errs(start_node, probe):
    proc = start_node('batwing_sim', 'sim_node',
                      params={'dt_s': 1e-6, 'lag_error_after_s': 4.0})
    wait_until(lambda: probe.first(ERROR) or not proc.alive(), 60.0, what='an ERROR status')
    assert proc.alive(), proc.output()[-2000:]
    levels = probe.levels()
    assert WARN in levels and levels.index(WARN) < levels.index(ERROR), levels
    level, message, values = probe.first(ERROR)
    assert 'behind its clock' in message, message
    assert int(values['samples_skipped']) > 0
