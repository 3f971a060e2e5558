# Currents of the two motors of the twin-motor gearbox (58:1, both output shafts in unison).
# Published by driver_node (measured, /batwing/motor_currents) and by sim_node (predicted by the
# twin, /batwing/sim/motor_currents) at the same rate, so the two streams line up sample by sample.
#
# Units: amperes [A]. Sign: positive current drives the motor forward (wing moving as commanded).
# The "upstroke" and "downstroke" motors are named as in the paper (Fig. 6/7): the two motors
# of the gearbox, which carry most of the load on the up- and the down-stroke respectively.
#
# header.stamp: time of the sample. Rig: the device clock (microseconds since its reset) mapped to
#   ROS time by an offset and drift estimate (driver_node); twin: the simulated time on the ROS clock.
# header.frame_id: empty. Currents are not spatial data, so no TF frame applies (REP-103/105
#   frames name coordinate systems; the source of a sample is the field below, not a frame).
#   Bags recorded before `source` existed carried the source in frame_id; readers fall back to it.
# source: who produced the sample, "rig" (measured by driver_node) or "twin" (predicted by
#   sim_node); analysis_node's low-passed copies (/batwing/analysis/lowpass/*) keep their input's.

string SOURCE_RIG="rig"
string SOURCE_TWIN="twin"

std_msgs/Header header
string source                  # SOURCE_RIG or SOURCE_TWIN

uint32 seq                     # sample sequence number from the source (device or twin); wraps at 2^32
float64 device_time_s          # source clock at the sample [s] (device micros / 1e6, or twin time)

float64 upstroke_raw_a         # upstroke motor current, calibrated, unfiltered [A]
float64 downstroke_raw_a       # downstroke motor current, calibrated, unfiltered [A]

# Causal Butterworth low-pass, second-order sections, state carried between samples,
# initialised at steady state on the first sample. Order and cutoff below.
float64 upstroke_filtered_a    # low-passed upstroke current [A]
float64 downstroke_filtered_a  # low-passed downstroke current [A]
float32 filter_cutoff_hz       # -3 dB cutoff of the low-pass [Hz]
uint8 filter_order             # Butterworth order

float32 motor_duty             # PWM duty applied to both motors at the sample, [-1, 1]
float64 flap_phase_rad         # crank / flap phase in [0, 2*pi) where sensed or simulated, NaN if not
