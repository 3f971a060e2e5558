# Full state of the twin (batwing_sim) at one instant, on /batwing/sim/wing_state.
#
# Units: SI (rad, rad/s, rad/s^2, N, N*m, m, A). Frame: the paper's base frame (Fig. 1), frame_id
# "batwing_base", origin at the shoulder joint, x along the shoulder (flapping) axis, y along the
# outstretched wing, z normal to the wing at q1 = 0; right-handed (REP-103). batwing_sim/MODEL.md
# fixes the details. Joint order: shoulder (q1), arm (q2), elbow (q3), wrist (q4).

std_msgs/Header header

float64 time_s                 # simulated time [s]
float64[4] q                   # joint angles [rad]
float64[4] qd                  # joint velocities [rad/s]
float64[4] qdd                 # joint accelerations [rad/s^2]
float64[3] lagrange            # constraint multipliers; lagrange[0] is the shoulder torque the gearbox supplies [N*m]
float64 constraint_residual    # norm of c(q) [rad]

float64 lift_n                 # lift magnitude (wing-normal force) [N]
float64 drag_n                 # drag magnitude (wing-tangential force) [N]
float64[3] aero_force          # aerodynamic force in the base frame [N]
float64[3] center_of_pressure  # centre of pressure in the base frame [m]
float64[3] membrane_generalized_force  # membrane generalised force on q2..q4 [N*m]
float64[3] tip                 # hand-tip position in the base frame [m]

float64 frequency_hz           # flapping frequency being followed [Hz]
float64 upstroke_current_a     # predicted upstroke motor current [A]
float64 downstroke_current_a   # predicted downstroke motor current [A]
