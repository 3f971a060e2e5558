# The reference recordings in this directory and what they must show (tests/test_bags_reference.py).
# Regenerate them with bags/make_reference_bags.sh (batwing-run with the hardware-free rig and the
# twin, one constant flapping frequency per bag).
duration_s: 16.0          # batwing-run --duration; the graph needs ~5 s to start, ~10 s flapping
settle_s: 3.0             # ignore this much after the profile starts (ramp 1 s, transients)
rate_tolerance: 0.02      # sample streams within 2 % of their nominal rate
frequency_tolerance: 0.03 # cycle frequency from the current peaks within 3 % of the command
amplitude_ratio_band: [0.8, 1.25]   # rig peak-to-peak over twin peak-to-peak (the rig's plant is
                                    # the twin plus sensor noise and ADC quantisation)
bags:
  ref_low:  {frequency_hz: 1.5, figure_eight: false}
  ref_mid:  {frequency_hz: 2.5, figure_eight: null}   # the paper's 5 pi rad/s; not asserted
  ref_high: {frequency_hz: 3.5, figure_eight: true}
