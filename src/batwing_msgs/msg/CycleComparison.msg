# Rig against twin, one flapping cycle at a time, published by analysis_node on
# /batwing/analysis/comparison when a cycle completes on both sources.
#
# Units: seconds, radians, dimensionless ratios. The lag is positive when the rig's filtered
# current lags the twin's. Computed on the low-passed currents.

std_msgs/Header header

string signal                  # "upstroke" or "downstroke"
float64 cycle_start_s          # start of the cycle on the ROS clock [s]
float64 cycle_period_s         # period of the cycle [s]
float64 phase_lag_s            # time lag of the rig behind the twin [s]
float64 phase_lag_rad          # the same as a phase of the flapping cycle [rad]
float64 amplitude_ratio        # peak-to-peak of the rig over peak-to-peak of the twin
float64 rig_mean_a             # mean rig current over the cycle [A]
float64 twin_mean_a            # mean twin current over the cycle [A]
