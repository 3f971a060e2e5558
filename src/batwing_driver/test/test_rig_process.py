"""The driver finds the hardware-free rig as an installed executable, never as an import."""

from __future__ import annotations

import os

import pytest

from batwing_driver.rig_process import FAKE_RIG, RigControlError, fake_rig_command


def test_the_installed_batwing_fake_rig_is_started_with_this_interpreter() -> None:
    import sys
    cmd = fake_rig_command()
    assert cmd[0] == sys.executable
    assert cmd[1].endswith(os.path.join('batwing_rig', 'lib', 'batwing_rig', FAKE_RIG))
    assert os.path.isfile(cmd[1])


def test_without_batwing_rig_installed_the_error_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    prefixes = os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join(
        p for p in prefixes if os.path.basename(p.rstrip(os.sep)) != 'batwing_rig'))
    with pytest.raises(RigControlError, match='needs the batwing_rig package, which is not '
                       'installed'):
        fake_rig_command()


def test_the_rig_command_line_carries_the_drivers_settings() -> None:
    from batwing_driver.rig_process import fake_rig_args
    args = fake_rig_args(1000, 0.8, ['--seed', '3'], ['c_v=1e-3', ''], max_rate_hz=2000)
    assert args[:10] == ['--backend', 'python', '--rate', '1000', '--exit-with-parent',
                         '--boot-on-connect', '--max-rate', '2000', '--max-duty', '0.8']
    assert args[10:] == ['--seed', '3', '--plant-set', 'c_v=1e-3']
    fil = fake_rig_args(5000, 0.5, backend='simavr', max_rate_hz=2000)
    assert fil[:2] == ['--backend', 'simavr'] and fil[fil.index('--max-rate') + 1] == '5000'


def test_the_rig_backend_parameter_offers_the_names_of_rig_process() -> None:
    # the one list of names the driver holds (the rig's registry checks it: test_rig_backend)
    from batwing_driver.config import PARAMS
    from batwing_driver.rig_process import RIG_BACKENDS
    spec = next(p for p in PARAMS if p.name == 'rig_backend')
    assert tuple(spec.choices) == RIG_BACKENDS and spec.default == RIG_BACKENDS[0]


@pytest.mark.slow
@pytest.mark.parametrize('lead_us', [0, 3000])
def test_the_rig_writes_each_sample_at_its_time_never_before(lead_us: int) -> None:
    # --lead-us: computed ahead, written at its instant; the write log (CLOCK_MONOTONIC once
    # write() returned) against each sample's due time from its device clock
    import time
    import tty

    from batwing_driver import protocol as proto
    from batwing_driver.rig_process import RigProcess
    rig = RigProcess(['--rate', '500', '--lead-us', str(lead_us)], temp_directory=True)
    try:
        fd = os.open(rig.port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(fd)
        dec, device_us = proto.Decoder(), {}
        rig.command('write_log')
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            for f in dec.feed(os.read(fd, 4096)):
                if isinstance(f, proto.Sample):
                    device_us[f.seq] = f.device_time_us
        state = rig.state()
        written = dict(rig.command('write_log')['write_log'])
        os.close(fd)
    finally:
        rig.stop()
    late = [written[s] * 1e-9 - (state['t_boot_monotonic'] +
                                 (us - state['clock_start_us']) * 1e-6)
            for s, us in device_us.items() if s in written]
    assert len(late) > 300
    assert min(late) > -20e-6, f'written {-min(late) * 1e3:.3f} ms before its time'
    assert sorted(late)[len(late) // 2] < 1.5e-3     # at its time, not held a lead too long
