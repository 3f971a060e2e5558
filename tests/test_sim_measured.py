"""sim_node driven by the rig's measured crank, as real processes over DDS.

driver_node (the hardware-free rig on a pseudo-terminal, its own plant) and sim_node (drive
measured, sim.yaml) run as installed executables; the test flaps the rig at 3.5 Hz, where the
virtual rig's drive saturates and its crank turns slower than commanded, and takes every
sample of both streams straight from DDS. Then:

- every twin sample has the stamp of the rig sample with its seq, and every rig sample from
  the twin's first on has exactly one twin sample (the streams line up sample by sample);
- the twin's crank phase is the rig's (it flaps at the rig's frequency, not the command's);
- recomputing the twin offline from the rig samples it took (batwing_sim.crank.MeasuredTwin,
  no ROS, the replay's engine, its orbit follower included, given the live record sim_node
  published) gives the published currents to 1e-9 A.

Midway sim_node is stopped (SIGSTOP) for STALL_S, longer than its phase_timeout_s, while the
rig flaps on: a stall of the twin's process, not silence of the rig, so the twin stays on the
measured drive and gives every rig sample of the stall its twin sample when it resumes
(batwing_sim.drive_switch, Stalls).
"""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest

from batwing_testing import (GraphProbe, NodeProcess, hold, new_domain_id, ros_env, share,
                             wait_until)
from batwing_common.topics import MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full
from batwing_common.stamps import stamp_ns
from batwing_common.link_state import LinkState

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE_HZ = 500
FLAP_HZ = 3.5
FLAP_S = 8.0
#: sim_node stopped this long: more than phase_timeout_s (0.5 s), less than what the DDS
#: transport holds for a stopped reader (Fast DDS's shared-memory port queue, 512 messages by
#: default: under 1 s of all it receives here). A 1.2 s stall overflowed it once in CI: the
#: reliable protocol repairs the loss only at a later heartbeat, the rig's samples stopped for
#: longer than phase_timeout_s of awake time, and the fallback then was the rule (MODEL.md).
STALL_S = 0.7


class StreamProbe(GraphProbe):
    """Both MotorCurrents streams, every sample, drained (not spun)."""

    def __init__(self, domain_id: int) -> None:
        from rclpy.serialization import deserialize_message

        from batwing_common.drain import DrainedSubscriptions
        from batwing_common.qos import SAMPLES
        from batwing_msgs.msg import MotorCurrents
        super().__init__(domain_id, 'measured_probe')
        self.rows: dict[str, list[tuple]] = {'rig': [], 'twin': []}

        def on(key: str, data: bytes, _info: dict) -> None:
            m = deserialize_message(data, MotorCurrents)
            ns = stamp_ns(m.header.stamp)
            self.rows[key].append((m.seq, ns, m.flap_phase_rad, m.device_time_s,
                                   m.upstroke_raw_a, m.downstroke_raw_a))
        self.drain = DrainedSubscriptions(self.context, 'measured_probe_drain', on)
        self.drain.add('rig', MotorCurrents, full(MOTOR_CURRENTS), SAMPLES)
        self.drain.add('twin', MotorCurrents, full(SIM_MOTOR_CURRENTS), SAMPLES)
        self.drain.start()
        self.subscribe_diagnostics(lambda name: name == 'sim_node: twin')
        self.record = None          # sim_node's live record (batwing_sim.live_record)

        def on_record(msg) -> None:
            from batwing_sim.live_record import KEY, LiveRecord, STATUS_NAME
            for st in msg.status:
                if st.name == STATUS_NAME:
                    self.record = LiveRecord.decode(
                        next(kv.value for kv in st.values if kv.key == KEY))
        from diagnostic_msgs.msg import DiagnosticArray
        self.node.create_subscription(DiagnosticArray, '/diagnostics', on_record, 10)
        self.spin_in_thread()

    def close(self) -> None:
        self.drain.close()
        super().close()


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    domain = new_domain_id()
    log_dir = tmp_path_factory.mktemp('sim-measured')
    env = ros_env(domain)
    probe = StreamProbe(domain)
    driver = NodeProcess('batwing_driver', 'driver_node', env, log_dir,
                         params={'sample_rate_hz': RATE_HZ})
    sim = NodeProcess('batwing_sim', 'sim_node', env, log_dir, ros_args=[
        '--params-file', str(share('batwing_sim') / 'config' / 'sim.yaml')],
        params={'publish_rate_hz': float(RATE_HZ)})
    try:
        probe.wait_status(lambda s: s.link_state == LinkState.UP, 90.0, 'driver link UP')
        sim.wait_for_output(r'twin up', 60.0)
        wait_until(lambda: len(probe.rows['twin']) > 50, 30.0, what='measured twin samples',
                   interval_s=0.1)
        probe.command(True, FLAP_HZ, 1.0)
        wait_until(lambda: probe.status is not None and probe.status.measured_frequency_hz > 3.0,
                   30.0, what='the rig flapping', interval_s=0.1)
        hold(FLAP_S / 2, 'the recording (the assertions wait on nothing)')
        sim.proc.send_signal(signal.SIGSTOP)
        try:
            hold(STALL_S, 'sim_node stalled while the rig flaps')
        finally:
            sim.proc.send_signal(signal.SIGCONT)
        hold(FLAP_S / 2, 'the recording after the stall')
        probe.sim_diag = probe.wait_diag(lambda d: d.get('drive_now') == 'measured' and
                                         'orbit_moves' in d, 10.0,
                                         'sim_node /diagnostics with the orbit follower')
        probe.command(False, 0.0, 0.0)
        hold(0.5, 'the stop recorded too')
        sim.stop()
        driver.stop()
        probe.drain.stop()
        while probe.drain.drain_once():     # what is still queued
            pass
        yield probe, sim
    finally:
        sim.stop()
        driver.stop()
        probe.close()


def _measured(probe) -> list[tuple]:
    """The twin samples paired with a rig sample: equal seq and equal stamp (the command
    schedule, before the first rig crank angle, stamps on its own grid with its own seq)."""
    rig = {(r[0], r[1]) for r in probe.rows['rig']}
    return [r for r in probe.rows['twin'] if (r[0], r[1]) in rig]


def test_one_twin_sample_per_rig_sample_with_its_stamp_and_seq(run):
    probe, sim = run
    rig = {r[0]: r for r in probe.rows['rig']}
    twin = _measured(probe)
    assert len(twin) > FLAP_S * RATE_HZ * 0.9
    seqs = [r[0] for r in twin]
    assert len(seqs) == len(set(seqs)), 'a rig sample with two twin samples'
    for seq, _stamp, phase, *_ in twin:
        assert phase == pytest.approx(rig[seq][2], abs=1e-12)   # the rig's crank angle
    first, last = seqs[0], seqs[-1]
    expected = [s for s in sorted(rig) if first <= s <= last and math.isfinite(rig[s][2])]
    assert sorted(seqs) == expected, 'rig samples without their twin sample'
    # once measured, the command schedule published nothing in between
    i0 = probe.rows['twin'].index(twin[0])
    others = [r for r in probe.rows['twin'][i0:] if r not in twin]
    assert not others, f'{len(others)} command-schedule samples inside the measured stretch'
    assert 'measured drive: the twin follows' in sim.output()
    d = probe.sim_diag      # the stall seen as one, and no fallback to the schedule
    assert int(d['drive_stalls']) >= 1 and float(d['drive_longest_stall_s']) >= STALL_S * 0.9
    assert d['command_fallbacks'] == '0' and d['measured_dropped_overlap'] == '0'
    assert 'no rig crank angle for' not in sim.output()


def test_the_twin_flaps_at_the_rigs_frequency_where_the_drive_saturates(run):
    probe, _ = run
    rig = np.array([(r[1], r[2]) for r in probe.rows['rig'] if math.isfinite(r[2])])
    t = (rig[:, 0] - rig[0, 0]) * 1e-9
    turns = np.unwrap(rig[:, 1]) / (2 * math.pi)
    late = t > t[-1] - 4.0 - 0.5
    late &= t < t[-1] - 0.5          # before the stop
    f_rig = np.polyfit(t[late], turns[late], 1)[0]
    assert f_rig < FLAP_HZ * 0.99, f'the drive did not saturate ({f_rig:.3f} Hz)'
    twin = np.array([(r[1], r[2]) for r in _measured(probe)])
    tt = (twin[:, 0] - rig[0, 0]) * 1e-9
    sel = (tt > t[-1] - 4.5) & (tt < t[-1] - 0.5)
    f_twin = np.polyfit(tt[sel], np.unwrap(twin[sel, 1]) / (2 * math.pi), 1)[0]
    assert f_twin == pytest.approx(f_rig, rel=1e-3)


def test_the_twin_is_a_function_of_the_rig_samples_alone(run):
    """The replay's engine on the rig samples the twin took reproduces the published twin."""
    from batwing_sim.crank import RigSample
    from batwing_sim.replay import ReplayConfig
    probe, _ = run
    twin = _measured(probe)
    rig = sorted(probe.rows['rig'], key=lambda r: r[0])
    first = twin[0][0]
    start = [i for i, r in enumerate(rig) if r[0] == first]
    assert start, 'the probe missed the rig sample the twin started on'
    # sim.yaml's parameters, the orbit follower included: its moves are a function of the rig
    # samples too (batwing_sim.orbit_follow)
    engine = ReplayConfig.from_parameters(None).twin()
    record = probe.record       # a search the stall made late: taken where the live one was
    if record is not None:
        engine.follower.take_at = dict(record.late)
        assert not record.missed, f'the live twin missed rig samples: {record.describe()}'
    out = {}
    for seq, stamp, phase, dev, up, down in rig[start[0]:]:
        s = engine.step(RigSample(stamp, seq, phase, dev, up, down))
        if s is not None:
            out[seq] = (s.upstroke_current_a, s.downstroke_current_a)
    # the follower ran live as in the replay (its figures on /diagnostics)
    live = probe.sim_diag
    assert engine.follower is not None
    assert int(live['orbit_moves']) <= engine.follower.state.moves
    assert int(live['orbit_searches']) <= engine.follower.state.searches
    compared = 0
    for seq, _, _, _, up, down in twin:
        if seq in out:
            assert out[seq][0] == pytest.approx(up, abs=1e-9)
            assert out[seq][1] == pytest.approx(down, abs=1e-9)
            compared += 1
    assert compared > FLAP_S * RATE_HZ * 0.9
