# batwing-explore design design_3_trial_233 (seed 0): mean upstroke saving -0.03 %, mean lift -0.191 mN at 1.5,2.5 Hz.
# sim_node --ros-args -p params_file:=docs/explore/designs/design_3_trial_233.yaml
# chord_weighting (beta) of this design: +0.2055. It is not a parameter of the
# parameter file: sim_node, the twin and load_params model the springs with a
# uniform stiffness along the chord, so they run this design with beta = 0
# (explore.json gives its figures both ways).
m_a_kg: 0.011
m_f_kg: 0.0198
m_h_kg: 0.021
l_a_m: 0.034
l_f_m: 0.062
l_h_m: 0.094
I_a_kg_m2:
- 3.3e-05
- 1.7e-07
- 3.3e-05
I_f_kg_m2:
- 6.2e-05
- 7.6e-07
- 6.3e-05
I_h_kg_m2:
- 1.0e-05
- 7.9e-07
- 1.1e-05
c_v_n_m_s: 0.002
ratio_3: 2.0
ratio_4: 2.0
q4_offset_deg: 20.0
c_r_m: 0.0063
c_t_m: 0.0014
chord_scale: 10.0
x_lr_fraction: 0.5666234339903601
x_lt_fraction: 0.6658591175591877
l0_m: 0.044291373298373606
k_n_per_m: 18.774283825663193
membrane_stiffness: density
membrane: true
alpha_a_deg: 3.0
cd0: 0.05
e_w: 1.0
a0_per_rad: 6.283185307179586
rho_kg_m3: 1.2041
v_inf_m_s: 5.0
aero: true
g_m_s2: 9.81
gyroscopic: false
amplitude_deg: 70.0
omega_rad_s: 15.707963267948966
q1_0_deg: -10.0
q10_reading: printed
motor:
  gear_ratio: 58.0
  efficiency: 0.6
  torque_constant_n_m_per_a: 0.0023
  resistance_ohm: 1.4
  no_load_current_a: 0.15
  stroke_share: 0.6
