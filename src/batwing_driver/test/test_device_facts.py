"""The device's facts have one home, the firmware's ``bw_config.h``; the Python mirror
``batwing_common.limits`` and every copy the driver and the hardware-free rig make of them must
agree with it. Each test parses the C++ text, so an edit of either side alone fails here."""

from __future__ import annotations

from pathlib import Path
import re

import pytest

from batwing_common import limits
from batwing_driver import config as driver_config
from batwing_driver import protocol as proto
from batwing_driver.link import LinkConfig

FW = Path(__file__).resolve().parents[1] / 'firmware' / 'batwing_fw'
HEADER = FW / 'bw_config.h'

_CONST = re.compile(r'^\s*const\s+\w+\s+(k\w+)\s*=\s*([0-9.]+)(?:UL|U|L|f)?\s*;', re.M)
_DEFINE = re.compile(r'^\s*#define\s+(BW_\w+)\s+([0-9.]+)(?:UL|U|L)?\b', re.M)

#: header constant -> (limits attribute, factor from the Python unit to the header's)
MIRROR = {
    'BW_BAUD_DEFAULT': ('BAUD', 1),
    'kWatchdogUs': ('WATCHDOG_S', 1e6),
    'kMaxFrequencyHz': ('MAX_FREQUENCY_HZ', 1),
    'kMaxDuty': ('MAX_DUTY', 1),
    'kDefaultSampleRateHz': ('DEFAULT_SAMPLE_RATE_HZ', 1),
    'kMinSampleRateHz': ('MIN_SAMPLE_RATE_HZ', 1),
    'kMaxSampleRateHz': ('MAX_SAMPLE_RATE_HZ', 1),
    'kStatusPeriodUs': ('STATUS_PERIOD_S', 1e6),
    'kTickUs': ('TICK_S', 1e6),
}


def header_facts(text: str | None = None) -> dict[str, float]:
    """Every numeric constant of bw_config.h: ``const T kName = N;`` and ``#define BW_X N``."""
    text = HEADER.read_text() if text is None else text
    found = {name: float(value) for name, value in _CONST.findall(text)}
    found.update({name: float(value) for name, value in _DEFINE.findall(text)})
    return found


def test_the_parser_reads_what_the_header_holds() -> None:
    sample = ('#define BW_BAUD_DEFAULT 250000UL  // x\nnamespace bw {\n'
              'const uint32_t kWatchdogUs = 123UL;  // y\nconst float kMaxDuty = 0.5f;\n}\n')
    assert header_facts(sample) == {'BW_BAUD_DEFAULT': 250000.0, 'kWatchdogUs': 123.0,
                                    'kMaxDuty': 0.5}


def test_every_header_fact_is_mirrored_in_batwing_common_limits() -> None:
    facts = header_facts()
    assert set(facts) == set(MIRROR), 'a constant of bw_config.h without a Python mirror ' \
        f'(or gone): {sorted(set(facts) ^ set(MIRROR))}'
    for name, (attr, factor) in MIRROR.items():
        assert getattr(limits, attr) * factor == pytest.approx(facts[name], rel=1e-12), \
            f'bw_config.h {name} = {facts[name]:g} but batwing_common.limits.{attr} = ' \
            f'{getattr(limits, attr)!r}'


def test_the_firmware_sources_take_the_facts_from_the_header() -> None:
    """ControllerConfig's defaults and the sketch's periods are the header's names, not
    numbers of their own (a literal there is a second home)."""
    ctl = (FW / 'bw_controller.h').read_text()
    body = ctl[ctl.index('struct ControllerConfig'):]
    body = body[:body.index('};')]
    for field, const in (('watchdog_us', 'kWatchdogUs'), ('max_frequency_hz', 'kMaxFrequencyHz'),
                         ('max_duty', 'kMaxDuty'), ('sample_rate_hz', 'kDefaultSampleRateHz'),
                         ('min_sample_rate_hz', 'kMinSampleRateHz'),
                         ('max_sample_rate_hz', 'kMaxSampleRateHz')):
        assert re.search(rf'\b{field}\s*=\s*{const}\s*;', body), (field, const)
    ino = (FW / 'batwing_fw.ino').read_text()
    assert re.search(r'kBaud\s*=\s*BW_BAUD\s*;', ino)
    assert re.search(r'kTickUs\s*=\s*bw::kTickUs\s*;', ino)
    assert re.search(r'kStatusUs\s*=\s*bw::kStatusPeriodUs\s*;', ino)
    assert '#define BW_BAUD ' not in ino, 'the baud is defined in bw_config.h'
    make = (FW / 'Makefile').read_text()
    assert re.search(rf'^MONITOR_BAUDRATE\s*=\s*{limits.BAUD}\s*$', make, re.M)


def test_the_driver_defaults_and_ranges_are_the_device_facts() -> None:
    specs = {s.name: s for s in driver_config.PARAMS}
    assert specs['baud'].default == limits.BAUD == LinkConfig(port='/dev/null').baud
    rate = specs['sample_rate_hz']
    assert rate.default == limits.DEFAULT_SAMPLE_RATE_HZ
    assert (rate.min, rate.max) == limits.SAMPLE_RATE_RANGE_HZ
    assert limits.MIN_SAMPLE_RATE_HZ == rate.min <= limits.MAX_SAMPLE_RATE_HZ <= rate.max
    assert specs['max_frequency_hz'].default == limits.MAX_FREQUENCY_HZ
    assert specs['max_duty'].max == limits.MAX_DUTY
    assert specs['heartbeat_period_s'].max < limits.WATCHDOG_S
    with pytest.raises(ValueError, match=rf'< {limits.WATCHDOG_S} s'):
        LinkConfig(port='/dev/null', heartbeat_period_s=limits.WATCHDOG_S)


def test_cmd_seq_has_one_modulus() -> None:
    from batwing_driver import commands, link
    assert commands.CMD_SEQ_MODULUS is proto.CMD_SEQ_MODULUS == 1 << 16
    assert not hasattr(link, 'CMD_SEQ_MODULUS')
    with pytest.raises(proto.ProtocolError, match='cmd_seq'):
        proto.encode(proto.Heartbeat(proto.CMD_SEQ_MODULUS))
    proto.encode(proto.Heartbeat(proto.CMD_SEQ_MODULUS - 1))
