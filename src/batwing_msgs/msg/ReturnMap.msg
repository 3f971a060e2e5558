# Return map of the peaks of one scalar signal (the paper's Fig. 7), published by analysis_node
# on /batwing/analysis/return_map each time a new peak of that signal is found.
#
# Units: those of the signal, named in `unit` ("A" for currents, "rad" for joint angles);
# times on the ROS clock; durations in seconds. Peak times are corrected for the group delay of
# the causal low-pass that preceded peak detection.

std_msgs/Header header

string signal                  # e.g. "rig/upstroke", "twin/downstroke", "twin/q2"
string unit                    # unit of the values below

float64[] peak_values          # recent peak values, oldest first
builtin_interfaces/Time[] peak_times   # their times
float64[] peak_n               # return map abscissae: peak n
float64[] peak_n1              # return map ordinates: peak n+1

uint32 peak_count              # peaks found since start
float64 mean                   # mean of the recent peaks
float64 spread                 # standard deviation of the recent peaks
float64 diagonal_distance      # RMS distance of the recent pairs from the diagonal peak_n1 = peak_n
float64 fixed_point_slope      # least-squares slope of the map at its fixed point (Floquet multiplier estimate), NaN if undetermined
bool settled                   # spread has stayed under the threshold
float64 settling_time_s        # time from the first peak to the first peak after which the spread stays under the threshold, NaN if not settled
float64 first_half_mean        # mean of the peaks of the first half of the record
float64 second_half_mean       # mean of the peaks of the second half
float64 first_half_spread      # standard deviation, first half
float64 second_half_spread     # standard deviation, second half
float64 cycle_frequency_hz     # flapping frequency from the last peak interval [Hz]
