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
    assert args[:8] == ['--rate', '1000', '--exit-with-parent', '--boot-on-connect',
                        '--max-rate', '2000', '--max-duty', '0.8']
    assert args[8:] == ['--seed', '3', '--plant-set', 'c_v=1e-3']
    fil = fake_rig_args(5000, 0.5, firmware_in_the_loop=True, max_rate_hz=2000)
    assert fil[0] == '--firmware-in-the-loop' and fil[fil.index('--max-rate') + 1] == '5000'
