"""The firmware-in-the-loop glue without simavr: the lock-step plant bridge (the one shipped
copy, batwing_rig.fil_backend.PlantBridge) and where the firmware tree is found."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from batwing_rig import fil
from batwing_rig.fil_backend import PlantBridge, source_hash


class CrankPlant:
    """A plant whose crank angle is scripted; records what the bridge hands it."""

    def __init__(self, thetas: list[float]) -> None:
        self.thetas = iter(thetas)
        self.calls: list[tuple[float, float, bool]] = []

    def step_to(self, t_s: float, _: object, duty: float, enabled: bool) -> SimpleNamespace:
        self.calls.append((t_s, duty, enabled))
        return SimpleNamespace(phase_rad=next(self.thetas), adc_up=600, adc_down=500)


def test_bridge_pulses_the_hall_once_per_turn_and_hands_on_the_mean_duty() -> None:
    turn = [0.5, 2.0, 4.0, 6.0, 0.2, 2.5, 5.0, 6.2, 0.1]   # two passes of theta = 0
    plant = CrankPlant(turn + [0.1])
    bridge = PlantBridge(plant)  # type: ignore[arg-type]
    levels = [bridge(2000 * (i + 1), 400, 600)[2] for i in range(len(turn))]
    assert levels == [True, True, True, True, False, True, True, True, False]
    assert bridge.pulses == 2 and bridge.pulse_us == [10000, 18000]
    assert plant.calls[0] == (0.002, 0.5, True)           # (400 + 600) / 2 permille
    assert bridge(20000, 0, 0)[:2] == (600, 500)  # type: ignore[comparison-overlap]
    assert plant.calls[-1][1:] == (0.0, False) and bridge.stopped_at_us == 20000


def test_bridge_takes_a_backward_step_under_half_a_turn_for_no_pulse() -> None:
    """A pass of the magnet is a drop of more than pi (half a turn): exactly math.pi, not a
    rounded 3.14159 (a drop between the two is a crank rocking back, not a turn)."""
    drop = 0.5 * (3.14159 + math.pi)
    plant = CrankPlant([6.0, 6.0 - drop, 6.0 - drop - math.pi - 1e-6, 0.0])
    bridge = PlantBridge(plant)  # type: ignore[arg-type]
    assert [bridge(1000 * i, 500, 500)[2] for i in range(1, 5)] == [True, True, False, True]
    assert bridge.pulses == 1


def test_firmware_dir_is_the_installed_tree_or_the_environment(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    installed = fil.firmware_dir()
    assert 'share' in installed.parts and (installed / 'batwing_fw').is_dir()
    assert len(source_hash(installed)) == 16
    monkeypatch.setenv(fil.FIRMWARE_DIR_ENV, str(tmp_path))
    with pytest.raises(fil.FilError, match=f'{tmp_path} holds no firmware tree'):
        fil.firmware_dir()
    (tmp_path / 'simavr').mkdir()
    for name in ('build.sh', 'simavr/build.sh'):
        (tmp_path / name).write_text('#!/bin/sh\n')
    assert fil.firmware_dir() == tmp_path
