"""The twin's orbit follower on the virtual rig (issue #22 §2, MODEL.md "Following the rig's
orbit"): plant.yaml's truth (c_v 2.6e-3 against the twin's 2e-3, its motor and sensor chain),
a 1 s ramp to 3.5 Hz where the drive saturates near 3.38 Hz and the model has two orbits. The
plant's wing and the twin, which ramped with it, end on the same orbit; the rig's currents
cannot tell the orbits apart by the margin (the model error is larger than the orbits'
difference), so the twin must not move.
"""

from __future__ import annotations

import math

import pytest

from batwing_common import limits
from batwing_rig import truth
from batwing_rig.plant import RigPlant
from batwing_sim.crank import RigSample
from batwing_sim.replay import ReplayConfig
from batwing_sim.schedule import FlapSchedule

RATE_HZ = 500
SECONDS = 14.0


@pytest.mark.slow
def test_no_move_where_the_virtual_rig_and_the_twin_share_an_orbit():
    plant = RigPlant(config=truth.load_plant(seed=1))
    sched = FlapSchedule(max_frequency_hz=10.0)
    sched.command(True, 3.5, 1.0, 0.5)
    cfg = ReplayConfig.from_parameters(None)          # sim.yaml's twin, follower on
    twin = cfg.twin()
    assert twin.follower is not None
    a, off = limits.CURRENT_A_PER_COUNT, limits.CURRENT_OFFSET_COUNTS
    for k in range(1, int(SECONDS * RATE_HZ) + 1):
        t = k / RATE_HZ
        out = plant.step_to(t, sched.frequency(t), 0.0, sched.running(t), 0.95)
        twin.step(RigSample(int(round(t * 1e9)), k, out.phase_rad, t,
                            (out.adc_up - off) * a, (out.adc_down - off) * a))
    st = twin.follower.state
    assert st.orbits == 2, st
    assert len(st.residuals_a) == 2, 'no evidence from the shadows'
    tab = twin.follower.table
    wing_orbit, d = tab.nearest(plant.wing.q2, plant.wing.q2_dot,
                                plant.theta_rad % (2 * math.pi))
    assert d < 0.1
    assert st.twin_orbit == wing_orbit
    assert st.moves == 0, twin.last_event
