"""One source for each fact of the rig: the copies in config files, node parameters and documents
are checked against their home, ``batwing_common.limits`` (itself checked against the firmware's
``bw_config.h`` by src/batwing_driver/test/test_device_facts.py). Plain file and import checks,
no processes."""

from __future__ import annotations

from pathlib import Path
import re

import pytest
import yaml

from batwing_common import limits
from batwing_common.params_file import node_parameters

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'src'


def _params(rel: str, node: str) -> dict:
    return node_parameters(yaml.safe_load((SRC / rel).read_text()), node)


def test_the_config_files_repeat_the_device_facts() -> None:
    drv = _params('batwing_driver/config/driver.yaml', 'driver_node')
    assert drv['baud'] == limits.BAUD
    assert drv['sample_rate_hz'] == limits.DEFAULT_SAMPLE_RATE_HZ
    assert drv['max_frequency_hz'] == limits.MAX_FREQUENCY_HZ
    sim = _params('batwing_sim/config/sim.yaml', 'sim_node')
    assert sim['publish_rate_hz'] == limits.DEFAULT_SAMPLE_RATE_HZ
    assert sim['max_frequency_hz'] == limits.MAX_FREQUENCY_HZ
    ana = _params('batwing_analysis/config/analysis.yaml', 'analysis_node')
    assert ana['sample_rate_hz'] == limits.DEFAULT_SAMPLE_RATE_HZ
    for rel in ('batwing_bringup/config/main_job.yaml',
                'batwing_bringup/config/profiles/identification.yaml'):
        assert _params(rel, 'flap_profile')['max_frequency_hz'] == limits.MAX_FREQUENCY_HZ, rel


def test_every_node_takes_the_same_sample_rate_default_and_range() -> None:
    """driver_node's rate, sim_node's publish rate and analysis_node's nominal input rate: one
    default, one range (the types stay: the driver's is the device's integer rate)."""
    from batwing_analysis.node import SPECS as ANALYSIS
    from batwing_driver.config import PARAMS as DRIVER
    from batwing_sim.node_params import SPECS as SIM

    def spec(specs: tuple, name: str):  # noqa: ANN202
        return next(s for s in specs if s.name == name)

    rates = [spec(DRIVER, 'sample_rate_hz'), spec(SIM, 'publish_rate_hz'),
             spec(ANALYSIS, 'sample_rate_hz')]
    for s in rates:
        assert s.default == limits.DEFAULT_SAMPLE_RATE_HZ, s
        assert (s.min, s.max) == limits.SAMPLE_RATE_RANGE_HZ, s
    assert limits.SAMPLE_RATE_RANGE_HZ[0] <= limits.MAX_SAMPLE_RATE_HZ <= \
        limits.SAMPLE_RATE_RANGE_HZ[1]


def test_every_flap_limit_defaults_to_the_firmware_limit() -> None:
    from batwing_bringup.profile_node import SPECS as PROFILE
    from batwing_driver.config import PARAMS as DRIVER
    from batwing_sim.node_params import SPECS as SIM
    for specs in (DRIVER, SIM, PROFILE):
        s = next(s for s in specs if s.name == 'max_frequency_hz')
        assert s.default == limits.MAX_FREQUENCY_HZ, s


# "watchdog" within a few words of "N ms": N must be the firmware's, except a bound (<= 500 ms,
# the protocol's promise) or a test's own setting ("the rig's watchdog at 50 ms").
_NOT_A_CLAIM = r'(?<![\d.])(?<![≤<=] )(?<!at )'
_WATCHDOG_MS = re.compile(rf'watchdog[^.\n]{{0,40}}?{_NOT_A_CLAIM}(\d+) ?ms'
                          rf'|{_NOT_A_CLAIM}(\d+) ?ms[^.\n]{{0,20}}?watchdog', re.I)


def _docs_and_sources() -> list[Path]:
    files = [ROOT / 'README.md', *SRC.glob('*/*.md'), *SRC.glob('*/firmware/*.md')]
    files += [f for f in SRC.glob('*/*/**/*.py') if '/test/' not in str(f)]
    files += [*(SRC / 'batwing_driver' / 'firmware' / 'batwing_fw').glob('*.*')]
    return sorted(set(files))


def test_no_document_or_docstring_states_another_watchdog() -> None:
    wd_ms = round(limits.WATCHDOG_S * 1e3)
    wrong = []
    for f in _docs_and_sources():
        for n, line in enumerate(f.read_text(errors='replace').splitlines(), 1):
            for m in _WATCHDOG_MS.finditer(line):
                if int(m.group(1) or m.group(2)) != wd_ms:
                    wrong.append(f'{f.relative_to(ROOT)}:{n}: {line.strip()}')
    assert not wrong, wrong


@pytest.mark.parametrize('text', [
    'the firmware watchdog (500 ms) stops', 'every 0.1 s (the firmware\'s watchdog is 500 ms)',
    'the 500 ms heartbeat watchdog'])
def test_the_watchdog_check_catches_a_wrong_figure(text: str) -> None:
    m = _WATCHDOG_MS.search(text)
    assert m and int(m.group(1) or m.group(2)) == 500


def test_the_protocol_document_states_the_device_facts() -> None:
    doc = (SRC / 'batwing_driver' / 'PROTOCOL.md').read_text()

    def spaced(n: int) -> str:   # 500000 -> "500 000", as the document writes numbers
        return f'{n:,}'.replace(',', ' ')

    assert f'**{spaced(limits.BAUD)} baud** by default' in doc
    assert f'**Maximum: {spaced(limits.MAX_SAMPLE_RATE_HZ)} samples/s at {spaced(limits.BAUD)} ' \
        'baud**' in doc
    assert f'{limits.MIN_SAMPLE_RATE_HZ}-{limits.MAX_SAMPLE_RATE_HZ} Hz with SET_SAMPLE_RATE' \
        in doc
    assert f'**Sample rate**: {limits.DEFAULT_SAMPLE_RATE_HZ} Hz by default' in doc
    assert f'**Watchdog**: {round(limits.WATCHDOG_S * 1e3)} ms' in doc
    assert f'frequency > {limits.MAX_FREQUENCY_HZ:g} Hz' in doc
    assert f'({limits.MAX_FREQUENCY_HZ:g} Hz, `kMaxFrequencyHz`' in doc
    fw = (SRC / 'batwing_driver' / 'firmware' / 'README.md').read_text()
    assert f'at {spaced(limits.BAUD)} baud' in fw


def test_the_bench_does_not_restate_the_samples_qos_depth() -> None:
    """The SAMPLES depth lives in batwing_common.qos; a bench comment quoting another drifted."""
    qos = (SRC / 'batwing_common' / 'batwing_common' / 'qos.py').read_text()
    depth = int(re.search(r'SAMPLES = QoSProfile\([^)]*depth=(\d+)', qos, re.S).group(1))
    for f in sorted((ROOT / 'bench').glob('*.py')):
        for n, line in enumerate(f.read_text().splitlines(), 1):
            m = re.search(r'SAMPLES depth (?:of )?(\d+)', line)
            assert m is None or int(m.group(1)) == depth, f'{f.name}:{n}: {line.strip()}'


def test_the_twin_and_the_message_codecs_read_no_environment_variable() -> None:
    """No behaviour of the twin or of the CDR codecs is chosen by an environment variable that
    no parameter shows (issue #27: BATWING_SIM_PUBLISH picked one of three encoders)."""
    files = sorted((SRC / 'batwing_sim' / 'batwing_sim').glob('*.py'))
    files += [SRC / 'batwing_common' / 'batwing_common' / f for f in ('cdr.py',
                                                                      'currents_cdr.py')]
    files += [SRC / 'batwing_driver' / 'batwing_driver' / 'conversions.py']
    bad = [f'{f.relative_to(SRC)}:{n}' for f in files
           for n, line in enumerate(f.read_text().splitlines(), 1)
           if re.search(r'\bos\.environ\b|\bgetenv\(', line)]
    assert not bad, bad
