"""driver_node as a process on the hardware-free rig (issue #24, motor safety): a malformed
stop still stops the motors, and after the rig went silent (its process frozen, as by a
starved host or a hung board) no resend restarts them until /batwing/arm.

The test starts the rig itself (``RigProcess``) and passes its port, so it can freeze the rig's
process (SIGSTOP, then SIGCONT); the test watches /batwing/rig_status, the driver's log and
the rig's own firmware state (its control socket).
"""

from __future__ import annotations

import math
import os
import signal
import tempfile

import pytest

from batwing_driver.config import PARAMS as DRIVER_PARAMS
from batwing_testing import (GraphProbe, NodeProcess, new_domain_id, period_bound_s, ros_env,
                             spec_default, wait_until)
from batwing_common.topics import ARM, full

pytestmark = pytest.mark.ros     # a rig and a driver_node: 5-7 s here, 12 s on a cold cache

RATE_HZ = 500
STATUS_PERIOD_S = 1.0 / spec_default(DRIVER_PARAMS, 'status_rate_hz')
SILENCE_S = spec_default(DRIVER_PARAMS, 'silence_timeout_s')
UP, TIMEOUT = 2, 3       # RigStatus.LINK_UP, LINK_TIMEOUT


class Graph:
    def __init__(self, log_dir) -> None:
        from batwing_driver.rig_process import RigProcess
        domain = new_domain_id()
        self.rig = RigProcess(['--rate', str(RATE_HZ)],
                              directory=tempfile.mkdtemp(prefix='bw-rig-'))
        self.probe = GraphProbe(domain, 'driver_stop_rules_probe')
        self.probe.spin_in_thread()
        self.proc = NodeProcess('batwing_driver', 'driver_node', ros_env(domain), log_dir,
                                params={'port': self.rig.port, 'sample_rate_hz': RATE_HZ})

    def lines(self, *words: str) -> list[str]:
        return [ln for ln in self.proc.output().splitlines() if all(w in ln for w in words)]

    def enabled(self) -> bool:
        return bool(self.rig.state()['firmware']['enabled'])

    def flap(self) -> None:
        """Arm at 2 Hz (re-arming first if a latch is set) and wait for the rig to run."""
        self.probe.trigger(full(ARM))
        self.probe.wait_status(lambda s: not s.stop_latched, period_bound_s(STATUS_PERIOD_S, 3),
                               'the latch clear')
        self.probe.command(True, 2.0, 0.5)
        wait_until(self.enabled, 5.0, what='the rig flapping')
        self.probe.wait_status(lambda s: s.motors_enabled and s.commanded_frequency_hz == 2.0,
                               period_bound_s(STATUS_PERIOD_S, 3), 'RigStatus: flapping')

    def close(self) -> None:
        if self.proc.alive():
            self.proc.stop()
        self.probe.close()
        os.kill(self.rig.pid, signal.SIGCONT)        # never leave it frozen
        self.rig.stop()


@pytest.fixture(scope='module')
def graph(tmp_path_factory):
    g = Graph(tmp_path_factory.mktemp('driver-stop-rules'))
    try:
        g.probe.wait_status(lambda s: s.link_state == UP, 60.0, 'driver link UP')
        yield g
    finally:
        g.close()


@pytest.mark.parametrize('frequency_hz, ramp_s, ignored', [
    (math.nan, 0.0, 'frequency_hz nan'),
    (-1.0, math.inf, 'ramp_s inf'),
    (0.0, math.nan, 'ramp_s nan'),
    (0.0, 100.0, 'ramp_s 100.0'),          # above the longest ramp (65 s)
    (0.0, -0.5, 'ramp_s -0.5'),
])
@pytest.mark.slow
def test_a_malformed_stop_stops_the_motors_and_says_what_it_ignored(graph, frequency_hz,
                                                                    ramp_s, ignored):
    g = graph
    g.flap()
    rejected = g.probe.latest().rejected_commands
    n = len(g.lines('ignored', ignored))
    g.probe.command(False, frequency_hz, ramp_s)
    wait_until(lambda: not g.enabled(), 3.0, what='the malformed stop stopping the rig')
    line = wait_until(lambda: g.lines('ignored', ignored)[n:], 3.0, what='the log line')
    assert len(line) == 1 and 'enable=False' in line[0], line
    st = g.probe.wait_status(lambda s: not s.motors_enabled and s.commanded_frequency_hz == 0.0,
                             period_bound_s(STATUS_PERIOD_S, 3), 'RigStatus: motors off')
    assert st.rejected_commands == rejected and ignored in st.last_error, st


@pytest.mark.slow
def test_after_the_rig_froze_a_resend_needs_arm(graph):
    """SIGSTOP the rig for longer than silence_timeout_s: the link times out, reconnects and
    disarms; the stop is latched, so the profile's resend restarts nothing; /batwing/arm
    lets the next one."""
    g = graph
    g.flap()
    os.kill(g.rig.pid, signal.SIGSTOP)
    try:
        g.probe.wait_status(lambda s: s.link_state == TIMEOUT,
                            period_bound_s(SILENCE_S, 1, fixed_s=1.0), 'LINK_TIMEOUT')
    finally:
        os.kill(g.rig.pid, signal.SIGCONT)
    st = g.probe.wait_status(lambda s: s.link_state == UP and s.stop_latched, 5.0,
                             'link UP again, the stop latched')
    assert 'link lost (UP -> TIMEOUT)' in st.last_error or g.lines('link lost (UP -> TIMEOUT)')
    wait_until(lambda: not g.enabled(), 3.0, what='the reconnect disarming the rig')
    before = st.rejected_commands
    g.probe.command(True, 2.0, 0.5)                  # flap_profile's resend
    st = g.probe.wait_status(lambda s: s.rejected_commands == before + 1, 3.0,
                             'the resend refused')
    assert 'stop latched (link lost' in st.last_error and 'call /batwing/arm' in st.last_error
    assert not g.enabled() and not st.motors_enabled
    assert g.probe.trigger(full(ARM)).success
    g.probe.wait_status(lambda s: not s.stop_latched, period_bound_s(STATUS_PERIOD_S, 3),
                        'the latch cleared')
    g.probe.command(True, 2.0, 0.5)
    wait_until(g.enabled, 5.0, what='flapping again after /batwing/arm')
    g.probe.command(False, 0.0, 0.0)
    wait_until(lambda: not g.enabled(), 3.0, what='stopped')
    assert g.proc.alive()
