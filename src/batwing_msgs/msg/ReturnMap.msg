# Return map of the peaks of one scalar signal (the paper's Fig. 7), published by analysis_node
# on /batwing/analysis/return_map each time a new point of that signal's map is found.
#
# Units: those of the signal, named in `unit` ("A" for currents, "rad" for joint angles);
# times on the ROS clock; durations in seconds. Peak times are corrected for the group delay of
# the causal low-pass that preceded peak detection.
#
# Points ("peaks" below) by `stroke`, from the flap phase the source reports
# (MotorCurrents.flap_phase_rad; the upstroke is phase [0, pi), the downstroke [pi, 2 pi)):
#   "upstroke" / "downstroke": the largest peak of the signal within that stroke, one per flap
#                 cycle (so a current with a hump in each stroke has one map per stroke);
#   "section":    the signal at flap phase `section_phase_rad` once per cycle (stroboscopic
#                 Poincare section);
#   "":           flap phase unknown: peaks picked by the dominance rule (relative_prominence).

std_msgs/Header header

string signal                  # e.g. "rig/upstroke", "twin/downstroke", "twin/q2"
string unit                    # unit of the values below
string stroke                  # which points: "upstroke", "downstroke", "section" or "" (above)
float64 section_phase_rad      # flap phase of the section [rad] (stroke "section"), else NaN

float64[] peak_values          # recent peak values, oldest first
builtin_interfaces/Time[] peak_times   # their times
float64[] peak_n               # return map abscissae: peak n
float64[] peak_n1              # return map ordinates: peak n+1

uint32 peak_count              # peaks of this signal and stroke found since start
float64 mean                   # mean of the recent peaks
float64 spread                 # standard deviation of the recent peaks
float64 diagonal_distance      # RMS distance of the recent pairs from the diagonal peak_n1 = peak_n
float64 fixed_point_slope      # least-squares slope of the map at its fixed point (Floquet multiplier estimate), NaN if undetermined; for period k > 1 the mean of branch_slopes
bool settled                   # periodic: the recent peaks form a period-k orbit (period > 0) and the spread of each branch has stayed under the threshold since settling_time_s
float64 settling_time_s        # time from the first peak to the first peak after which the spread (per branch) stays under the threshold, NaN if not settled
uint8 period                   # k of the period-k orbit (k flap cycles) of the recent peaks, 1..4; 0: none recognised
float64[] branch_means         # per branch j = 0..period-1 (peaks numbered n = j mod period): mean of its recent peaks
float64[] branch_spreads       # standard deviation of each branch's recent peaks
float64[] branch_slopes        # least-squares slope of p_n+period on p_n per branch (its fixed point's multiplier), NaN if undetermined
float64 first_half_mean        # mean of the peaks of the first half of the record
float64 second_half_mean       # mean of the peaks of the second half
float64 first_half_spread      # standard deviation, first half
float64 second_half_spread     # standard deviation, second half
float64 cycle_frequency_hz     # 1 / the last peak interval [Hz]: the flapping frequency where there is one peak per cycle (stroke or section known)
