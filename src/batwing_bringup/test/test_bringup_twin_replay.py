"""batwing-twin-replay on small synthetic bags written with the recorder's writer.

The "recorded" twin is computed here the way sim_node computes it (MeasuredTwin stepped on
every rig sample with the phase offset added, SampleCdr's bytes, the first samples' output
dropped as the live twin drops it behind its command schedule, a few command-schedule samples
before), so the replay must find the start, use the recorded parameters and equal it exactly.
"""

from __future__ import annotations

import json
import math

import pytest

from batwing_analysis.bagio import read_bag, typestore
from batwing_analysis.replay import read_drive, replay_bag
from batwing_analysis.synthetic import motor_currents_msg
from batwing_bringup.msgdefs import MessageDefinitions
from batwing_bringup.recorder import BagWriter, TopicSpec, default_qos_dict
from batwing_bringup.twin_replay import EXIT_DIFFERENT, main
from batwing_sim.conversions import SampleCdr
from batwing_sim.crank import MeasuredTwin, RigSample
from batwing_sim.params import load_params
from batwing_sim.replay import TWIN_TOPICS
from batwing_common.topics import MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, SIM_WING_STATE, full

RIG = full(MOTOR_CURRENTS)
DIAG, DIAG_TYPE = '/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'
T0_NS = 1_700_000_000_000_000_000
DT_NS = 2_000_000
PARAMS = {'joint_damping_n_m_s': 0.003, 'rig_phase_offset_rad': 0.4, 'dt_s': 0.0025,
          'bridge_max_s': 0.1, 'crank_window': 8, 'crank_window_s': 0.02, 'params_file': '',
          'frame_id': 'batwing_base', 'publish_wing_state': True, 'drive': 'measured',
          'publish_rate_hz': 500.0}
DROPPED = 2       # the live twin's first rig samples, output dropped


def _rig_samples(n: int = 400) -> list[RigSample]:
    """A crank speeding up from 2.5 Hz, a 3-sample gap (bridged), a NaN phase, a 0.3 s gap
    (restart from rest)."""
    out, seq, t_ns = [], 10, T0_NS
    for i in range(n):
        if i == 150:
            seq += 3
            t_ns += 3 * DT_NS
        if i == 300:
            seq += 150
            t_ns += 150 * DT_NS
        t = (t_ns - T0_NS) * 1e-9
        phase = (2 * math.pi * (2.5 * t + 0.4 * t * t)) % (2 * math.pi)
        if i == 200:
            phase = math.nan
        out.append(RigSample(t_ns, seq, phase, t))
        seq += 1
        t_ns += DT_NS
    return out


def _live_twin(rig: list[RigSample], params: dict, dropped: int = DROPPED
               ) -> list[tuple[int, int, tuple[bytes, ...]]]:
    """What sim_node publishes for these rig samples: (stamp, seq, five CDR messages), the
    first ``dropped`` samples' output dropped behind its command schedule."""
    p = load_params(None).with_(c_v_n_m_s=params['joint_damping_n_m_s'])
    engine = MeasuredTwin(p, max_step_s=params['dt_s'], bridge_max_s=params['bridge_max_s'],
                          window=params['crank_window'], window_s=params['crank_window_s'])
    cdr = SampleCdr(p.ratio_3, p.ratio_4, params['frame_id'])
    out = []
    for k, rs in enumerate(rig):
        phase = rs.phase_rad
        if math.isfinite(phase):
            phase = (phase + params['rig_phase_offset_rad']) % (2 * math.pi)
        s = engine.step(RigSample(rs.stamp_ns, rs.seq, phase, rs.device_time_s))
        if s is not None and k >= dropped:
            out.append((rs.stamp_ns, rs.seq, cdr.fill(s, rs.stamp_ns)))
    return out


def _write(path, rig, twin, params=None, command_samples=3, storage='mcap', diagnostics=()):
    """A bag with the rig samples, the twin messages, (optionally) sim_node's parameters and
    /diagnostics messages ((log_ns, CDR) pairs), in log-time order (a message logged 0.5 ms
    after its stamp)."""
    store = typestore()
    defs = MessageDefinitions()
    qos = (default_qos_dict(depth=1000),)
    rows = [(log_ns, DIAG, data) for log_ns, data in diagnostics]
    for rs in rig:
        m = motor_currents_msg(store, rs.stamp_ns * 1e-9, rs.seq, 0.3, 0.2, 'rig', rs.phase_rad)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(rs.stamp_ns, 1_000_000_000)
        m.device_time_s = rs.device_time_s
        rows.append((rs.stamp_ns + 500_000, RIG,
                     bytes(store.serialize_cdr(m, 'batwing_msgs/msg/MotorCurrents'))))
    # the command schedule before the measured drive: its own grid and seq
    cmd = _live_twin(rig[:command_samples + DROPPED], {**PARAMS, 'rig_phase_offset_rad': 1.0})
    for k, (stamp, _, msgs) in enumerate(cmd[:command_samples]):
        stamp -= 5 * DT_NS + 123_457
        for (topic, _), data in zip(TWIN_TOPICS, _restamp(msgs, stamp, seq=k + 1)):
            rows.append((stamp + 600_000, topic, data))
    for stamp, _, msgs in twin:
        for (topic, _), data in zip(TWIN_TOPICS, msgs):
            rows.append((stamp + 700_000, topic, data))
    rows.sort(key=lambda r: r[0])
    with BagWriter(path, storage=storage) as w:
        ids = {}
        for topic, msgtype in [(RIG, 'batwing_msgs/msg/MotorCurrents'), *TWIN_TOPICS,
                               *([(DIAG, DIAG_TYPE)] if diagnostics else [])]:
            definition, rihs01 = defs.get(msgtype)
            ids[topic] = w.add_topic(TopicSpec(topic, msgtype, definition, rihs01, qos))
        if params is not None:
            w.set_custom_data('batwing.parameters.sim_node', json.dumps(params))
        for log_ns, topic, data in rows:
            w.write(ids[topic], log_ns, data)
    return path


def _restamp(msgs, stamp_ns, seq):
    """Messages with another stamp (the command schedule's grid) and, for MotorCurrents,
    another seq (the schedule's own count)."""
    out = []
    store = typestore()
    for (_, msgtype), data in zip(TWIN_TOPICS, msgs):
        m = store.deserialize_cdr(data, msgtype)
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        if hasattr(m, 'seq'):
            m.seq = seq
        out.append(bytes(store.serialize_cdr(m, msgtype)))
    return out


@pytest.fixture(scope='module')
def rig():
    return _rig_samples()


@pytest.fixture(scope='module')
def recorded(rig):
    return _live_twin(rig, PARAMS)


@pytest.mark.slow
def test_replay_equals_the_recorded_twin_from_the_recorded_parameters(tmp_path, rig, recorded,
                                                                      capsys):
    bag = _write(tmp_path / 'in', rig, recorded, PARAMS)
    assert main([str(bag), '--out', str(tmp_path / 'out')]) == 0
    out = capsys.readouterr().out
    assert 'sim_node parameters: recorded in the bag' in out
    assert f'{DROPPED} rig samples before the first recorded measured twin sample' in out
    # the bag's figures: 1 NaN phase (no sample; the next is a 1-sample gap to the engine),
    # 1 gap of 3 (bridged), 1 restart after 150 missing
    n_in = len(rig)
    assert (f'replay: {n_in} rig samples in, {n_in - 1} twin samples out, 2 gaps (154 samples '
            f'missing), 1 restarts, 0 divergences, 1 without crank angle') in out
    assert f'{n_in - 1 - DROPPED} samples paired; 0 recorded measured twin samples without a ' \
           f'replayed partner, {DROPPED} replayed without a recorded partner; 3 recorded twin ' \
           f'samples of the command schedule' in out
    assert 'equal: the replay equals the recorded twin within 1e-09' in out
    doc = json.loads((tmp_path / 'out' / 'replay.json').read_text())
    assert doc['equal'] and doc['comparison']['largest']['abs_difference'] == 0.0
    wing = doc['comparison']['topics'][full(SIM_WING_STATE)]['max_abs_difference']
    assert len(wing) == 36 and set(wing.values()) == {0.0}
    # the output bag, read by our reader: the twin's topics, one message per twin sample
    data = read_bag(tmp_path / 'out' / 'bag')
    assert sorted(data.topics) == sorted(t for t, _ in TWIN_TOPICS)
    assert all(n == n_in - 1 for _, n in data.topics.values())
    twin = data.currents['twin']
    assert twin.seq.tolist() == [rs.seq for rs in rig if math.isfinite(rs.phase_rad)]
    assert twin.source == 'twin'


def _diagnostics(log_ns: int, statuses: dict[str, dict[str, str]]) -> tuple[int, bytes]:
    """One /diagnostics message: status name -> its key/value pairs."""
    store = typestore()
    D = store.types
    arr = D['diagnostic_msgs/msg/DiagnosticArray'](
        header=D['std_msgs/msg/Header'](stamp=D['builtin_interfaces/msg/Time'](
            sec=log_ns // 10**9, nanosec=log_ns % 10**9), frame_id=''),
        status=[D['diagnostic_msgs/msg/DiagnosticStatus'](
            level=0, name=name, message='', hardware_id='batwing_twin',
            values=[D['diagnostic_msgs/msg/KeyValue'](key=k, value=v) for k, v in kv.items()])
            for name, kv in statuses.items()])
    return log_ns, bytes(store.serialize_cdr(arr, DIAG_TYPE))


@pytest.mark.slow
def test_the_live_twins_record_makes_a_replay_of_what_it_missed_equal(tmp_path, rig, capsys):
    """The live twin never got 30 of the bag's rig samples (a DDS loss: the recorder has
    them) and said so in /diagnostics (batwing_sim.live_record): the replay skips them and
    equals it; the same bag without that record differs, and says where the replay has
    samples the recording lacks."""
    from batwing_sim.live_record import KEY, LiveRecord, STATUS_NAME
    lost = set(range(60, 90))
    seen = [rs for i, rs in enumerate(rig) if i not in lost]
    twin = _live_twin(seen, PARAMS)
    engine = MeasuredTwin(load_params(None))
    for rs in seen:
        engine.step(rs)
    rec = LiveRecord.of(engine)
    assert (rig[59].seq, rig[59].stamp_ns, rig[90].seq, rig[90].stamp_ns) in rec.missed
    counters = {'rig_samples_missing': '184', 'command_fallbacks': '0', 'drive_stalls': '1'}
    diag = [_diagnostics(rig[100].stamp_ns, {'sim_node: twin': counters,
                                             STATUS_NAME: {KEY: rec.encode()}})]
    with_record = _write(tmp_path / 'rec', rig, twin, PARAMS, diagnostics=diag)
    assert main([str(with_record), '--out', str(tmp_path / 'o1')]) == 0
    out = capsys.readouterr().out
    assert ('live twin: record 3 seq gaps in the rig samples the live twin took: replayed as '
            'the live twin ran (30 rig samples of the bag it never got skipped); its last '
            '/diagnostics: rig_samples_missing 184, command_fallbacks 0, drive_stalls 1') in out
    assert 'equal: the replay equals' in out
    doc = json.loads((tmp_path / 'o1' / 'replay.json').read_text())
    assert doc['skipped_rig_samples'] == 30 and doc['live_counters']['drive_stalls'] == '1'
    bare = _write(tmp_path / 'bare', rig, twin, PARAMS,
                  diagnostics=[_diagnostics(rig[100].stamp_ns, {'sim_node: twin': counters})])
    assert main([str(bare), '--out', str(tmp_path / 'o2')]) == EXIT_DIFFERENT
    out = capsys.readouterr().out
    assert 'live twin: record none recorded' in out
    assert (f'replayed without a recorded partner, by rig seq: {rig[0].seq}-{rig[1].seq} (2), '
            f'{rig[60].seq}-{rig[89].seq} (30)') in out


def test_a_start_far_behind_the_schedules_stamps_is_found_from_the_twins_time(tmp_path, rig,
                                                                            capsys):
    """On a loaded machine the live twin once dropped its first 235 samples' output behind
    its command schedule's stamps, more than the 50 the start search looks back. The first
    recorded measured sample's device_time_s (the twin's time since its first sample) says
    where it started: the replay equals it from there."""
    twin = _live_twin(rig, PARAMS, dropped=120)
    bag = _write(tmp_path / 'in', rig, twin, PARAMS)
    assert main([str(bag), '--out', str(tmp_path / 'out')]) == 0
    out = capsys.readouterr().out
    assert (f'start: rig seq {rig[0].seq}, 120 rig samples before the first recorded measured '
            f'twin sample') in out
    assert 'equal: the replay equals' in out


def test_the_mcap_reader_with_its_ros2_decoder_reads_the_output(tmp_path, rig, recorded):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = _write(tmp_path / 'in', rig, recorded, PARAMS)
    assert main([str(bag), '--out', str(tmp_path / 'out')]) == 0
    f = next((tmp_path / 'out' / 'bag').glob('*.mcap'))
    with f.open('rb') as stream:
        got = [(c.topic, m.flap_phase_rad) for _, c, _, m in
               make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
               if c.topic == full(SIM_MOTOR_CURRENTS)]
    assert len(got) == len(rig) - 1 and all(0.0 <= ph < 2 * math.pi for _, ph in got)


@pytest.mark.slow
def test_without_recorded_parameters_sim_yaml_is_used_and_says_so(tmp_path, rig, recorded,
                                                                 capsys):
    bag = _write(tmp_path / 'in', rig, recorded, params=None, storage='sqlite3')
    code = main([str(bag), '--out', str(tmp_path / 'out')])
    out, err = capsys.readouterr()
    assert 'not recorded in the bag: sim.yaml defaults' in out
    # sim.yaml's damping and phase offset are not the live twin's: the replay differs, one line
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        'batwing-twin-replay: the replay differs from the recorded twin: largest difference')
    assert list((tmp_path / 'out' / 'bag').glob('*.db3'))


@pytest.mark.slow
def test_a_changed_field_is_named(tmp_path, rig, recorded, capsys):
    store = typestore()
    k = 100
    stamp, seq, msgs = recorded[k]
    m = store.deserialize_cdr(msgs[4], 'batwing_msgs/msg/WingState')
    m.lift_n += 3e-9
    bad = list(recorded)
    bad[k] = (stamp, seq, (*msgs[:4], bytes(store.serialize_cdr(m, 'batwing_msgs/msg/WingState'))))
    bag = _write(tmp_path / 'in', rig, bad, PARAMS)
    assert main([str(bag), '--out', str(tmp_path / 'out'), '--tolerance', '1e-8']) == 0
    capsys.readouterr()
    assert main([str(bag), '--out', str(tmp_path / 'out2')]) == 1
    out, err = capsys.readouterr()
    assert 'above tolerance: lift_n 3e-09' in out
    assert 'largest difference 3e-09 in /batwing/sim/wing_state lift_n' in err


def test_a_rig_only_bag_replays_from_its_first_rig_sample(tmp_path, rig, capsys):
    bag = _write(tmp_path / 'in', rig, [], PARAMS, command_samples=0)
    assert main([str(bag), '--out', str(tmp_path / 'out')]) == 0
    out = capsys.readouterr().out
    assert 'start: the first rig sample (the bag has no recorded twin)' in out
    assert 'no recorded twin in the bag: nothing to compare with' in out
    # the library: the same samples as the live twin, from the first rig sample on
    got = []
    res = replay_bag(read_drive(bag), sink=lambda *a: got.append(a[1:3]))
    assert res.comparison is None and res.start_index == 0
    assert got == [(rs.stamp_ns, rs.seq) for rs in rig if math.isfinite(rs.phase_rad)]


def _error_line(capsys) -> str:
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and 'Traceback' not in err, err
    return lines[0]


@pytest.mark.slow
def test_bad_input_is_one_line(tmp_path, rig, recorded, capsys):
    assert main([str(tmp_path / 'nope')]) == 2
    assert 'does not exist' in _error_line(capsys)
    bag = _write(tmp_path / 'cut', rig, recorded, PARAMS)
    f = next(bag.glob('*.mcap'))
    f.write_bytes(f.read_bytes()[:f.stat().st_size // 2])
    assert main([str(bag), '--out', str(tmp_path / 'o1')]) == 2
    assert 'truncated or corrupt' in _error_line(capsys)
    # a bag with the twin but no rig samples
    bag = tmp_path / 'twin_only'
    with BagWriter(bag) as w:
        definition, rihs01 = MessageDefinitions().get('batwing_msgs/msg/MotorCurrents')
        tid = w.add_topic(TopicSpec(full(SIM_MOTOR_CURRENTS),
                                    'batwing_msgs/msg/MotorCurrents', definition, rihs01))
        w.write(tid, T0_NS, recorded[0][2][3])
    assert main([str(bag), '--out', str(tmp_path / 'o2')]) == 2
    assert full(MOTOR_CURRENTS) in _error_line(capsys)
    # rig samples without a crank angle
    nan = [RigSample(r.stamp_ns, r.seq, math.nan, r.device_time_s) for r in rig[:20]]
    bag = _write(tmp_path / 'nan', nan, [], PARAMS, command_samples=0)
    assert main([str(bag), '--out', str(tmp_path / 'o3')]) == 2
    assert 'no rig sample with a crank angle' in _error_line(capsys)
    # a parameter the twin refuses
    bag = _write(tmp_path / 'badp', rig[:20], [], {**PARAMS, 'crank_window': 0},
                 command_samples=0)
    assert main([str(bag), '--out', str(tmp_path / 'o4')]) == 2
    assert 'window' in _error_line(capsys)
