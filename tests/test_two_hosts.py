"""The lab's two-host graph, on two network namespaces joined by a veth pair (root only).

"rig" runs driver_node (with its hardware-free rig); "workstation" runs recorder_node and a probe
(tests/two_host_probe.py) that commands a flap, counts every sample for 30 s and calls
/batwing/stop. Both sides use ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the lab's setting) and the
same ROS_DOMAIN_ID; Fast DDS is held to UDPv4 (FASTDDS_BUILTIN_TRANSPORTS), since on one kernel
its shared-memory transport would otherwise carry the data past the veth. Each namespace has
only its loopback and its end of the veth (10.x addresses of the test's own), so no packet can
leave them; the test checks that, and that the samples really crossed the veth (its byte
counters).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import re
import shutil
import signal
import subprocess
import sys

import pytest

from batwing_testing import NAMESPACE_ARGS, executable, ros_env, stop_process, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RATE_HZ = 500
DURATION_S = 30.0
PROBE = Path(__file__).resolve().parent / 'two_host_probe.py'


def _why_not() -> str | None:
    if os.geteuid() != 0:
        return 'needs root (network namespaces and a veth pair)'
    if shutil.which('ip') is None:
        return 'needs iproute2 (ip)'
    return None


def _ip(*args: str) -> str:
    return subprocess.run(['ip', *args], check=True, capture_output=True, text=True).stdout


class TwoHosts:
    """Two namespaces, a veth pair, addresses 10.231.N.1 (rig) and 10.231.N.2 (workstation)."""

    def __init__(self) -> None:
        n = os.getpid() % 250
        self.rig, self.ws = f'bw{os.getpid()}rig', f'bw{os.getpid()}ws'
        self.rig_if, self.ws_if = f'bwv{n}r', f'bwv{n}w'
        self.addr = {self.rig: f'10.231.{n}.1', self.ws: f'10.231.{n}.2'}
        _ip('netns', 'add', self.rig)
        _ip('netns', 'add', self.ws)
        _ip('link', 'add', self.rig_if, 'type', 'veth', 'peer', 'name', self.ws_if)
        for ns, dev in ((self.rig, self.rig_if), (self.ws, self.ws_if)):
            _ip('link', 'set', dev, 'netns', ns)
            _ip('-n', ns, 'addr', 'add', f'{self.addr[ns]}/24', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')
            _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)  # DDS discovery

    def interfaces(self, ns: str) -> list[str]:
        out = _ip('-n', ns, '-o', 'link', 'show')
        return sorted(line.split(':')[1].strip().split('@')[0] for line in out.splitlines())

    def counter(self, ns: str, dev: str, name: str) -> int:
        return int(subprocess.run(['ip', 'netns', 'exec', ns, 'cat',
                                   f'/sys/class/net/{dev}/statistics/{name}'],
                                  check=True, capture_output=True, text=True).stdout)

    def popen(self, ns: str, cmd: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
        out = open(log, 'wb')
        return subprocess.Popen(['ip', 'netns', 'exec', ns, *cmd], env=env, stdout=out,
                                stderr=subprocess.STDOUT)

    def close(self) -> None:
        for ns in (self.rig, self.ws):
            subprocess.run(['ip', 'netns', 'del', ns], capture_output=True)


@pytest.fixture
def hosts():
    why = _why_not()
    if why:
        pytest.skip(why)
    h = TwoHosts()
    try:
        yield h
    finally:
        h.close()


def test_driver_on_the_rig_host_rest_on_the_workstation(hosts, domain_id, tmp_path):
    env = ros_env(domain_id, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                              'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'})
    assert hosts.interfaces(hosts.rig) == sorted(['lo', hosts.rig_if])
    assert hosts.interfaces(hosts.ws) == sorted(['lo', hosts.ws_if])
    rx0 = hosts.counter(hosts.ws, hosts.ws_if, 'rx_bytes')
    bag = tmp_path / 'bag'
    driver = hosts.popen(hosts.rig, [str(executable('batwing_driver', 'driver_node')),
                                     '--ros-args', *NAMESPACE_ARGS,
                                     '-p', f'sample_rate_hz:={RATE_HZ}'],
                         env, tmp_path / 'driver.log')
    recorder = hosts.popen(hosts.ws, [str(executable('batwing_bringup', 'recorder_node')),
                                      '--ros-args', *NAMESPACE_ARGS, '-p', f'output:={bag}',
                                      '-p', 'metadata_nodes:=[""]'],
                           env, tmp_path / 'recorder.log')
    try:
        # the probe's window opens once the workstation's recorder records the samples
        wait_until(lambda: 'recording /batwing/motor_currents' in
                   (tmp_path / 'recorder.log').read_text(errors='replace'), 60.0,
                   what='the recorder to subscribe to /batwing/motor_currents')
        probe = subprocess.run(['ip', 'netns', 'exec', hosts.ws, sys.executable, str(PROBE),
                                '--duration', str(DURATION_S)], env=env, capture_output=True,
                               text=True, timeout=DURATION_S + 120)
        logs = ''.join(f'\n--- {p.name}:\n{p.read_text(errors="replace")[-1500:]}'
                       for p in (tmp_path / 'driver.log', tmp_path / 'recorder.log'))
        assert probe.stdout.strip(), f'probe printed nothing: {probe.stderr[-2000:]}{logs}'
        result = json.loads(probe.stdout.strip().splitlines()[-1])
        assert probe.returncode == 0 and 'error' not in result, \
            f'probe exit {probe.returncode}: {result}\n{probe.stderr[-2000:]}{logs}'
    finally:
        for proc in (recorder, driver):
            if proc.poll() is None:
                stop_process(proc, signal.SIGINT, timeout_s=10.0)
    rx = hosts.counter(hosts.ws, hosts.ws_if, 'rx_bytes') - rx0

    from batwing_analysis.bagio import read_bag
    seqs = [int(s) for s in read_bag(bag).currents['rig'].seq]
    window = [s for s in seqs if result['first_seq'] <= s <= result['last_seq']]
    bag_gaps = sum(max(0, b - a - 1) for a, b in zip(window, window[1:]))
    result.update(rx_bytes=rx, bag_samples=len(window), bag_gaps=bag_gaps)

    # samples, commands and the stop service worked across the link
    assert result['commanded_frequency_hz'] == pytest.approx(2.0)
    assert result['stop_success'] is True and result['motors_enabled_after_stop'] is False
    # none lost at 500 Hz over 30 s, in order, by the probe and in the workstation's recording
    assert result['gaps'] == 0 and result['out_of_order'] == 0, result
    assert result['samples'] == result['last_seq'] - result['first_seq'] + 1
    assert result['samples'] >= 0.9 * RATE_HZ * DURATION_S, result
    assert window == list(range(result['first_seq'], result['last_seq'] + 1)), result
    # ... and they crossed the veth: at least the sample payloads' bytes arrived on it
    assert rx > result['samples'] * 100, result
    assert recorder.returncode == 0 and driver.returncode == 0


def test_the_main_job_on_the_workstation_drives_the_rig_host(hosts, domain_id, tmp_path):
    """The README's recipe: driver_node on the rig host, ``batwing-run --remote-driver`` (twin,
    analysis, recorder, flap profile) on the workstation; the job completes and its bag holds
    the rig's samples, none lost while it flapped, and the twin's."""
    env = ros_env(domain_id, {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET',
                              'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'})
    driver = hosts.popen(hosts.rig, [str(executable('batwing_driver', 'driver_node')),
                                     '--ros-args', *NAMESPACE_ARGS,
                                     '-p', f'sample_rate_hz:={RATE_HZ}'],
                         env, tmp_path / 'driver.log')
    try:
        job = subprocess.run(
            ['ip', 'netns', 'exec', hosts.ws, str(executable('batwing_bringup', 'batwing-run')),
             '--remote-driver', '--domain', str(domain_id), '--frequency', '2.0',
             '--duration', '15', '--out', str(tmp_path / 'runs'), '--no-report', '--quiet'],
            env=env, capture_output=True, text=True, timeout=240)
    finally:
        stop_process(driver, signal.SIGINT, timeout_s=10.0)
    assert job.returncode == 0, f'{job.stdout[-3000:]}\n{job.stderr[-2000:]}'
    assert 'PROBLEM' not in job.stdout
    from batwing_analysis.bagio import read_bag
    bag = next((tmp_path / 'runs').glob('*/bag'))
    data = read_bag(bag)
    assert {'rig', 'twin'} <= set(data.currents), f'{data.topics}\n{job.stdout[-3000:]}'
    rig, twin = data.currents['rig'], data.currents['twin']
    assert len(rig) >= 0.9 * RATE_HZ * 15
    # the twin is driven by the rig's measured crank across the link: one twin sample per rig
    # sample (equal seq and stamp) from its first one on; it starts once sim_node is up,
    # after the recorder has begun taking the rig's samples, so its span is the shorter one
    pairs = {(int(q), round(float(t), 6)) for q, t in zip(rig.seq, rig.t)}
    paired = [(int(q), round(float(t), 6)) for q, t in zip(twin.seq, twin.t)
              if (int(q), round(float(t), 6)) in pairs]
    assert paired, 'no twin sample paired with a rig sample'
    first, last = paired[0][0], paired[-1][0]
    in_span = sum(1 for q in rig.seq if first <= int(q) <= last)
    assert len(paired) >= 0.99 * in_span, (len(paired), in_span)
    assert (last - first) / RATE_HZ >= 10.0, 'the twin followed the rig for too short a time'
    # and it followed the rig before the first flap command: the profile waits for the twin's
    # samples (wait_for_twin), which reach it once discovery across the link matched it with
    # the driver (seconds after sim_node subscribed to flap_command; the twin began 2.7 s
    # after the rig, and missed the start of the stroke, before the profile waited for it).
    # sim_node's log names the rig sample it began on (the bag's first twin sample may come
    # later: the recorder subscribes to the twin's topics once it sees them)
    first_flap = min(t for t, on, _ in data.flap_commands if on)
    log = next((tmp_path / 'runs').glob('*/logs/sim_node.log')).read_text()
    began = re.search(r"follows the rig's crank from rig seq (\d+)", log)
    assert began, log[-2000:]
    at_flap = next(int(q) for q, t in zip(rig.seq, rig.t) if float(t) >= first_flap)
    assert int(began.group(1)) <= at_flap, (began.group(0), at_flap)
    seq = [int(s) for s in rig.seq]
    assert seq == list(range(seq[0], seq[0] + len(seq))), 'rig samples lost across the link'
    assert driver.returncode == 0
