"""The Python firmware emulation and batwing-fake-rig take their defaults from the device facts
(``batwing_common.limits``, mirrored from the firmware's ``bw_config.h``)."""

from __future__ import annotations

from batwing_common import limits


def test_the_python_firmware_emulation_defaults_are_the_device_facts() -> None:
    from batwing_rig.firmware import FirmwareConfig
    from batwing_rig.server import build_parser
    cfg = FirmwareConfig()
    assert (cfg.sample_rate_hz, cfg.min_sample_rate_hz, cfg.max_sample_rate_hz) == (
        limits.DEFAULT_SAMPLE_RATE_HZ, limits.MIN_SAMPLE_RATE_HZ, limits.MAX_SAMPLE_RATE_HZ)
    assert (cfg.max_frequency_hz, cfg.max_duty, cfg.watchdog_s, cfg.status_period_s) == (
        limits.MAX_FREQUENCY_HZ, limits.MAX_DUTY, limits.WATCHDOG_S, limits.STATUS_PERIOD_S)
    args = build_parser().parse_args([])
    assert (args.rate, args.max_rate, args.max_frequency, args.max_duty, args.watchdog) == (
        limits.DEFAULT_SAMPLE_RATE_HZ, limits.MAX_SAMPLE_RATE_HZ, limits.MAX_FREQUENCY_HZ,
        limits.MAX_DUTY, limits.WATCHDOG_S)
