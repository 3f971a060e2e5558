# Table I of the seed paper ("Passive Dynamics of High Frequency Bat Wing Flapping with an
# Anisotropic Membrane"), section II, as the twin's default parameters. SI units unless the key
# says otherwise (_deg). Every entry can be overridden: load_params(path, overrides={key: value}).
# Choices between readings of the printed text are documented in ../MODEL.md (table of typos).

# --- links (arm a, forearm f, hand h); COM at each link's midpoint (Table I: l_COM = l_i/2)
m_a_kg: 11.0e-3            # arm mass [kg]
m_f_kg: 19.8e-3            # forearm mass [kg]
m_h_kg: 21.0e-3            # hand mass [kg]
l_a_m: 34.0e-3             # arm length, shoulder to elbow [m]
l_f_m: 62.0e-3             # forearm length, elbow to wrist [m]
l_h_m: 94.0e-3             # hand length, wrist to hand tip [m]
I_a_kg_m2: [3.3e-5, 0.017e-5, 3.3e-5]   # arm inertia about its COM, link frame (x, y along link, z) [kg m^2]
I_f_kg_m2: [6.2e-5, 0.076e-5, 6.3e-5]   # forearm inertia about its COM, link frame [kg m^2]
I_h_kg_m2: [1.0e-5, 0.079e-5, 1.1e-5]   # hand inertia about its COM, link frame [kg m^2]
c_v_n_m_s: 2.0e-3           # viscous damping of every joint, Q_damp = -c_v * qdot [N m s/rad]; Table I prints 0.0 (one decimal): read as a small value, since the paper reports an attractor (MODEL.md); 0.0 = as printed

# --- constraints (eq. 1): q3 = ratio_3 * q2, q4 = ratio_4 * q3 - q4_offset
ratio_3: 2.0               # q3 / q2 (elastic coupling, eq. 1 row 2)
ratio_4: 2.0               # (q4 + q4_offset) / q3 (eq. 1 row 3)
q4_offset_deg: 20.0        # wrist offset in eq. 1 row 3 [deg]

# --- membrane (eq. 6): trapezoid, spanwise linear springs
c_r_m: 6.3e-3              # root chord as printed in Table I [m] (see chord_scale)
c_t_m: 1.4e-3              # tip chord as printed in Table I [m] (see chord_scale)
chord_scale: 10.0          # factor applied to both printed chords (10: the 63 mm / 14 mm reading, MODEL.md)
x_lr_fraction: 0.2         # leading-edge root offset from the shoulder along x, times c_r (Table I: 0.2 c_r)
x_lt_fraction: 0.5         # leading-edge tip offset from the hand tip along x, times c_t (Table I: 0.5 c_t)
l0_m: 5.0e-2               # spring rest length [m]
k_n_per_m: 27.0            # spring stiffness k [N/m]
membrane_stiffness: density  # 'density': k per metre of chord, integrated over x as printed; 'total': k shared by the whole chord (k/c_r per metre)
membrane: true             # false: no membrane force (Q_k = 0)

# --- aerodynamics (eq. 7-9): quasi-steady blade element on the trapezoid
alpha_a_deg: 3.0           # geometric (= effective) angle of attack; also the base frame tilt to gravity [deg]
cd0: 0.05                  # zero-lift drag coefficient C_D0 [-]
e_w: 1.0                   # Oswald span efficiency e_w [-]
a0_per_rad: 6.283185307179586  # 2-D lift-curve slope a_0 [1/rad] (printed pi; thin-airfoil 2*pi, MODEL.md)
rho_kg_m3: 1.2041          # air density [kg/m^3]
v_inf_m_s: 5.0             # free-stream speed v_inf [m/s]
aero: true                 # false: no aerodynamic force (Q_aero = 0)

# --- gravity and dynamics options
g_m_s2: 9.81               # gravitational acceleration [m/s^2]
gyroscopic: false          # include omega x (I omega) for the links' rotational rows (missing as printed, MODEL.md)

# --- flapping (eq. 1): q1 = -A cos(phase) + q1_mean, phase = omega t for the paper's run
amplitude_deg: 70.0        # flapping amplitude A [deg]
omega_rad_s: 15.707963267948966  # flapping angular frequency omega = 5 pi [rad/s] (2.5 Hz)
q1_0_deg: -10.0            # q1_0 as printed in Table I [deg]
q10_reading: printed       # 'printed': q1 = A cos(wt + pi) - q1_0 (eq. 1), mean +10 deg; 'additive': mean = q1_0 = -10 deg

# --- twin-motor gearbox (Tamiya 70097, two FA-130 class motors, shafts in unison); estimates
motor:
  gear_ratio: 58.0           # motor shaft turns per output (crank) turn [-] (paper: 58:1)
  efficiency: 0.6            # gearbox efficiency, motoring direction [-] (estimate)
  torque_constant_n_m_per_a: 2.3e-3  # motor torque constant K_t [N m/A] (FA-130 at 3 V, estimate)
  resistance_ohm: 1.4        # armature resistance [ohm] (estimate; used for the voltage)
  no_load_current_a: 0.15    # no-load current of one motor while turning [A] (estimate)
  stroke_share: 0.6          # fraction of the load the motor named for the current stroke carries [-]
