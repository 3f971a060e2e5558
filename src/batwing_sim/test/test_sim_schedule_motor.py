"""Flap schedule semantics and the motor model."""

import math

import numpy as np
import pytest

from batwing_sim import motor
from batwing_sim.params import MotorParams
from batwing_sim.schedule import FlapSchedule, ScheduleError


def test_ramp_up_phase_integrates_frequency():
    s = FlapSchedule(max_frequency_hz=8.0)
    s.command(True, 2.0, 1.0, 1.0)
    assert s.frequency(1.0) == 0.0 and s.frequency(1.5) == pytest.approx(1.0)
    assert s.frequency(2.0) == 2.0 and s.frequency(5.0) == 2.0
    # phase = 2 pi int f: 0.5 * 2 * 1 over the ramp, then 2 Hz
    assert s.phase(2.0) == pytest.approx(2 * math.pi * 1.0)
    assert s.phase(3.0) == pytest.approx(2 * math.pi * 3.0)
    # numeric integral of f equals the phase at any time
    ts = np.linspace(1.0, 3.7, 20001)
    f = np.array([s.frequency(t) for t in ts])
    integral = np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(ts))
    assert s.phase(3.7) == pytest.approx(2 * math.pi * integral, rel=1e-6)


def test_retarget_midway_and_stop():
    s = FlapSchedule()
    s.command(True, 4.0, 2.0, 0.0)
    s.command(True, 1.0, 1.0, 1.0)        # from 2 Hz (mid-ramp) to 1 Hz
    assert s.frequency(1.0) == pytest.approx(2.0)
    assert s.frequency(1.5) == pytest.approx(1.5)
    ph = s.phase(1.0)
    assert 0.0 <= ph < 2 * math.pi
    s.command(False, 0.0, 0.5, 3.0)
    assert s.running(3.2) and s.frequency(3.25) == pytest.approx(0.5)
    assert not s.running(3.5) and s.frequency(4.0) == 0.0
    assert s.phase(10.0) == pytest.approx(s.phase(3.5))   # stopped: the phase holds
    s.command(True, 2.0, 0.0, 4.0)                          # ramp 0: a step
    assert s.frequency(4.0) == 2.0


@pytest.mark.parametrize('args,word', [
    ((True, float('nan'), 1.0, 0.0), 'frequency_hz'), ((True, 20.0, 1.0, 0.0), 'frequency_hz'),
    ((True, -1.0, 1.0, 0.0), 'frequency_hz'), ((True, 1.0, -1.0, 0.0), 'ramp_s'),
    ((True, 1.0, float('inf'), 0.0), 'ramp_s'),
])
def test_bad_commands(args, word):
    with pytest.raises(ScheduleError, match=word):
        FlapSchedule(max_frequency_hz=10.0).command(*args)


def test_shoulder_path_derivatives():
    s = FlapSchedule()
    s.command(True, 3.0, 0.8, 0.0)
    A, m = 1.2, 0.17
    for t in (0.1, 0.5, 0.79, 1.3):
        q, qd, qdd = s.shoulder(t, A, m)
        h = 1e-6
        assert qd == pytest.approx((s.shoulder(t + h, A, m)[0] - s.shoulder(t - h, A, m)[0])
                                   / (2 * h), rel=1e-6, abs=1e-8)
        assert qdd == pytest.approx((s.shoulder(t + h, A, m)[1] - s.shoulder(t - h, A, m)[1])
                                    / (2 * h), rel=1e-5, abs=1e-5)


def test_motor_currents_power_balance_and_sharing():
    m = MotorParams(gear_ratio=58.0, efficiency=0.6, torque_constant_n_m_per_a=2e-3,
                    resistance_ohm=1.0, no_load_current_a=0.1, stroke_share=0.7)
    c = motor.currents(m, 0.05, 1.0, 2 * math.pi * 2.5, q1_dot=1.0)
    tau_m = 0.05 / (58 * 0.6)
    assert c.motor_torque_n_m == pytest.approx(tau_m)
    assert c.upstroke_a == pytest.approx(0.7 * tau_m / 2e-3 + 0.1)
    assert c.downstroke_a == pytest.approx(0.3 * tau_m / 2e-3 + 0.1)
    d = motor.currents(m, 0.05, 1.0, 2 * math.pi * 2.5, q1_dot=-1.0)
    assert d.downstroke_a == pytest.approx(c.upstroke_a)
    # back-driven: the motors see the torque times the efficiency
    b = motor.currents(m, -0.05, 1.0, 2 * math.pi * 2.5, q1_dot=1.0)
    assert b.motor_torque_n_m == pytest.approx(-0.05 * 0.6 / 58)
    # at rest: no no-load current
    r = motor.currents(m, 0.0, 1.0, 0.0, q1_dot=0.0)
    assert r.upstroke_a == 0.0 and r.downstroke_a == 0.0
