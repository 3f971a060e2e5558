"""player_node: a replayed bag, fed to a fresh analysis_node, reproduces the recorded analysis.

The middle-frequency reference bag (bags/, recorded live by batwing-run) holds the rig's and the
twin's currents and the return maps analysis_node computed from them at the time. The player
replays only the two current streams (with /clock; analysis_node runs with use_sim_time), a
recorder records the new analysis output, and every peak of the original return maps (after the
filters' start-up) must be found again: same signal, same time, same value.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from batwing_testing import NodeProcess, new_domain_id, ros_env, share, wait_until
from batwing_common.topics import ANALYSIS_RETURN_MAP, MOTOR_CURRENTS, SIM_MOTOR_CURRENTS, full
from batwing_common.stamps import stamp_ns

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DOMAIN_ID = new_domain_id()     # the module's graph
ROOT = Path(__file__).resolve().parents[1]
BAG = ROOT / 'bags' / 'ref_mid'
INPUTS = [full(MOTOR_CURRENTS), full(SIM_MOTOR_CURRENTS)]
SETTLE_S = 2.0  # ignore peaks this close to the start of the replayed input (filter start-up)


def _peaks(bag: Path) -> tuple[dict[str, dict[int, float]], int]:
    """signal -> {peak time [ns] -> value} over all ReturnMap messages; first input stamp."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    store = get_typestore(Stores.EMPTY)
    peaks: dict[str, dict[int, float]] = {}
    first_input = None
    with Reader(bag) as reader:
        for conn in reader.connections:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        for conn, _, raw in reader.messages():
            if conn.topic == full(ANALYSIS_RETURN_MAP):
                m = store.deserialize_cdr(raw, conn.msgtype)
                d = peaks.setdefault(m.signal, {})
                for t, v in zip(m.peak_times, m.peak_values):
                    d[stamp_ns(t)] = float(v)
            elif conn.topic in INPUTS and first_input is None:
                m = store.deserialize_cdr(raw, conn.msgtype)
                first_input = stamp_ns(m.header.stamp)
    return peaks, first_input or 0


def _flushed_peaks(bag: Path) -> dict[str, dict[int, float]]:
    """The return-map peaks already flushed into the recorder's (still open) MCAP file."""
    from mcap.records import Channel, Message, Schema
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    from batwing_bringup.recover import read_mcap_records
    peaks: dict[str, dict[int, float]] = {}
    for path in bag.glob('*.mcap'):
        store = get_typestore(Stores.EMPTY)
        schemas: dict[int, str] = {}
        channels: dict[int, str] = {}
        for rec in read_mcap_records(path)[0]:
            if isinstance(rec, Schema) and rec.name not in store.fielddefs:
                store.register(get_types_from_msg(rec.data.decode(), rec.name))
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                channels[rec.id] = schemas.get(rec.schema_id, '')
            elif isinstance(rec, Message) and channels.get(rec.channel_id):
                m = store.deserialize_cdr(rec.data, channels[rec.channel_id])
                d = peaks.setdefault(m.signal, {})
                for t, v in zip(m.peak_times, m.peak_values):
                    d[stamp_ns(t)] = float(v)
    return peaks


def _missing(recorded, replayed, start: int) -> list[tuple[str, int]]:
    out = []
    for signal, peaks in recorded.items():
        got = replayed.get(signal, {})
        for t_ns in peaks:
            if t_ns >= start and not any(abs(t - t_ns) <= 1000 for t in got):
                out.append((signal, t_ns))
    return out


def test_replay_reproduces_recorded_return_maps(tmp_path) -> None:
    assert (BAG / 'metadata.yaml').is_file(), f'reference bag {BAG} missing (bags/README.md)'
    recorded, t_first = _peaks(BAG)
    assert recorded, 'the reference bag holds no return maps'
    env = ros_env(DOMAIN_ID)
    logs = tmp_path / 'logs'
    out = tmp_path / 'replayed'
    analysis_yaml = share('batwing_analysis') / 'config' / 'analysis.yaml'
    with NodeProcess('batwing_analysis', 'analysis_node', env, logs,
                     ros_args=['--params-file', str(analysis_yaml)],
                     params={'use_sim_time': True}) as analysis, \
            NodeProcess('batwing_bringup', 'recorder_node', env, logs, params={
                'output': str(out), 'topics': [full(ANALYSIS_RETURN_MAP)],
                'graph_scan_period_s': 0.1, 'metadata_nodes': ['']}) as recorder:
        recorder.wait_for_output(r'recording /batwing/analysis/return_map', timeout_s=30)
        with NodeProcess('batwing_bringup', 'player_node', env, logs,
                         args=[str(BAG), '--topics', *INPUTS, '--clock', '--delay',
                               '1.0']) as player:
            assert player.proc.wait(timeout=60) == 0, player.output()[-2000:]
        # the last peaks come once analysis_node has worked through its intake
        start = t_first + int(SETTLE_S * 1e9)
        try:
            wait_until(lambda: not _missing(recorded, _flushed_peaks(out), start), 10,
                       interval_s=0.5, what='the recorded peaks on replay')
        except TimeoutError:
            pass  # the comparison below says which peaks are missing
        assert analysis.alive()
        assert recorder.stop(timeout_s=10) == 0
    replayed, _ = _peaks(out)
    missing = _missing(recorded, replayed, start)
    assert not missing, f'{len(missing)} recorded peaks not found on replay: {missing[:5]}'
    checked = 0
    for signal, peaks in recorded.items():
        for t_ns, value in peaks.items():
            if t_ns < start:
                continue
            got = replayed.get(signal, {})
            match = [v for t, v in got.items() if abs(t - t_ns) <= 1000]
            assert match, f'{signal}: recorded peak at {t_ns} ns not found on replay'
            assert match[0] == pytest.approx(value, rel=1e-9, abs=1e-12), signal
            checked += 1
    assert checked >= 10, f'only {checked} peaks compared'
