# The reference recordings in this directory and what they must show (tests/test_bags_reference.py).
# Regenerate them with bags/make_reference_bags.sh (batwing-run with the hardware-free rig and the
# twin, one constant flapping frequency per bag).
duration_s: 10.0          # batwing-run --duration, counted from the first flap command
# left out to keep the bags small: the low-passed currents (analysis output recomputed from the
# recorded raw currents by batwing-analyze) and the twin's full WingState (joint states, tip and
# wrench are recorded)
exclude_regex: '^/batwing/analysis/lowpass/|^/batwing/sim/wing_state$'
settle_s: 3.0             # ignore this much after the profile starts (ramp 1 s, transients)
rate_tolerance: 0.02      # sample streams within 2 % of their nominal rate
# Each flapping cycle loads the gearbox twice (down- and upstroke), so the motor current has two
# peaks per cycle: the return maps' cycle frequency (from peak intervals) is 2 f.
peaks_per_cycle: 2
frequency_tolerance: 0.03 # that peak frequency within 3 % of peaks_per_cycle * commanded frequency
amplitude_ratio_band: [0.5, 2.0]    # rig peak-to-peak over twin peak-to-peak: the rig's plant is
                                    # the twin's model with friction, noise and ADC quantisation
bags:
  ref_low:  {frequency_hz: 1.5, figure_eight: false}
  ref_mid:  {frequency_hz: 2.5, figure_eight: null}   # the paper's 5 pi rad/s; not asserted
  ref_high: {frequency_hz: 3.5, figure_eight: true}
