"""The rig's fixed facts, one Python home for every package (ROS-free, no imports).

The device facts (firmware 1.x) mirror the firmware's config header
``src/batwing_driver/firmware/batwing_fw/bw_config.h``, their one home;
``src/batwing_driver/test/test_device_facts.py`` parses that header and fails if a value here
drifts from it, and ``tests/test_one_source.py`` fails if a copy in a YAML file, a parameter
default or a document drifts from this module. The driver, the hardware-free rig, the twin
(sim_node) and the analysis take their defaults and ranges from here; none of them needs to
import batwing_driver for it.
"""

from __future__ import annotations

# ---- the device (bw_config.h) ------------------------------------------------------------
BAUD: int = 500_000
"""UART baud of the flashed firmware image (``BW_BAUD_DEFAULT``; PROTOCOL.md "Link")."""
WATCHDOG_S: float = 0.3
"""No valid command for this long while enabled stops the motors (``kWatchdogUs``)."""
MAX_FREQUENCY_HZ: float = 6.0
"""SetFrequency above this is refused with NACK OUT_OF_RANGE (``kMaxFrequencyHz``)."""
MAX_DUTY: float = 1.0
"""|duty| limit of SetDuty and of the speed loop (``kMaxDuty``)."""
DEFAULT_SAMPLE_RATE_HZ: int = 500
"""Sample rate after a reset, and every node's default rate (``kDefaultSampleRateHz``)."""
MIN_SAMPLE_RATE_HZ: int = 10
"""Lowest rate SetSampleRate accepts (``kMinSampleRateHz``)."""
MAX_SAMPLE_RATE_HZ: int = 2000
"""Highest rate SetSampleRate accepts: what 500 kbaud, the ADC and the CPU hold
(``kMaxSampleRateHz``; PROTOCOL.md "Throughput budget")."""
STATUS_PERIOD_S: float = 0.1
"""Period of the device's periodic STATUS frame (``kStatusPeriodUs``)."""
TICK_S: float = 0.002
"""Period of the firmware's controller tick: ramp, watchdog, speed loop (``kTickUs``)."""

# ---- the host ----------------------------------------------------------------------------
HOST_MAX_SAMPLE_RATE_HZ: int = 20_000
"""Highest sample rate a node's rate parameter takes. Above the Uno's MAX_SAMPLE_RATE_HZ on
purpose: over a pseudo-terminal the hardware-free rig has no UART, and
``bench/driver_max_rate.py`` measures how far the host side goes (a real board NACKs a rate
above MAX_SAMPLE_RATE_HZ)."""
SAMPLE_RATE_RANGE_HZ: tuple[int, int] = (MIN_SAMPLE_RATE_HZ, HOST_MAX_SAMPLE_RATE_HZ)
"""The range of every node's sample-rate parameter: driver_node ``sample_rate_hz``, sim_node
``publish_rate_hz`` and analysis_node ``sample_rate_hz``, so that one rate fits all three."""

# ---- the current sensors (the board's, not the firmware's: it sends raw ADC counts) --------
ADC_FULL_SCALE_V: float = 5.0
"""The Uno's ADC reference (AVcc, 5 V) [V]."""
ADC_COUNTS: int = 1024
"""The Uno's 10-bit ADC: counts per full scale."""
ACS712_V_PER_A: float = 0.185
"""Sensitivity of the ACS712ELCTR-05B (the 5 A part) at a 5 V supply [V/A]."""
CURRENT_A_PER_COUNT: float = ADC_FULL_SCALE_V / ADC_COUNTS / ACS712_V_PER_A
"""Nominal current-sensor gain: 5 V / 1024 counts / 0.185 V/A = 0.0264 A per count (the
driver's ``current_a_per_count`` default, the rig plant's sensor, the fit's conversion)."""
CURRENT_OFFSET_COUNTS: float = 512.0
"""Nominal ADC reading at 0 A: the ACS712's output at Vcc / 2 (``current_offset_counts``)."""
