# analysis_node parameters (ROS params-file format). batwing-analyze reads the same file, so
# the offline analysis of a bag uses the settings the node ran with.
/**/analysis_node:
  ros__parameters:
    joint_signals: ''            # e.g. 'q2' (names from the twin's URDF): Poincare section
    sample_rate_hz: 500.0        # [Hz], the driver's and the twin's default rate
    cutoff_hz: 20.0              # [Hz], -3 dB, must be below sample_rate_hz / 2
    filter_order: 4
    # current_prominence_a [A]: not repeated here; its default, and why, is in
    # batwing_analysis/pipeline.py (AnalysisConfig); set it here only to differ from it
    angle_prominence_rad: 0.05   # [rad]
    peak_window_s: 1.0           # [s]
    relative_prominence: 0.6     # flap phase unknown only: one peak per cycle when a current
                                 # has two humps (with the phase: one peak per stroke per cycle)
    recent_peaks: 50
    settle_spread_rel: 0.02
    settle_window: 5             # points per branch: period-k test and settling's final value
    section_phase_rad: 0.0       # [rad] flap phase of the stroboscopic section (0: stroke bottom)
    lowpass_decimation: 1
    intake_period_s: 0.01        # [s]; shorter costs CPU (bench/analysis_live.py)
    diagnostics_period_s: 1.0    # [s]
