"""driver_node's parameters (``PARAMS``) and their checked values (:class:`DriverConfig`).

ROS-free: the node declares ``PARAMS`` and builds a :class:`DriverConfig` from the values.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import shlex

from batwing_common import flap_rules, limits
from batwing_common.params import ParameterError, ParamSpec
from batwing_driver.commands import CommandLimits
from batwing_driver.rig_process import RIG_BACKENDS

PARAMS = (
    ParamSpec('port', '', 'serial device of the rig (e.g. /dev/serial/by-id/...); empty: start '
              'the hardware-free rig on a pseudo-terminal and use it', read_only=True),
    ParamSpec('baud', limits.BAUD, f'serial baud rate (the firmware: {limits.BAUD})',
              min=9600, max=4000000),
    ParamSpec('sample_rate_hz', limits.DEFAULT_SAMPLE_RATE_HZ,
              f'sample rate asked of the device [Hz] (the Uno firmware takes '
              f'{limits.MIN_SAMPLE_RATE_HZ}..{limits.MAX_SAMPLE_RATE_HZ}; above that only the '
              f'hardware-free rig)', min=limits.SAMPLE_RATE_RANGE_HZ[0],
              max=limits.SAMPLE_RATE_RANGE_HZ[1]),
    ParamSpec('lowpass_cutoff_hz', 20.0, '-3 dB cutoff of the published filtered current [Hz]'
              ', at most 0.45 x sample_rate_hz; tunable (the filter carries its state over)',
              min=0.01, max=2500.0, read_only=False),
    ParamSpec('lowpass_order', 4, 'Butterworth order of the low-pass', min=1, max=12),
    ParamSpec('current_offset_counts', limits.CURRENT_OFFSET_COUNTS,
              'current-sensor ADC reading at 0 A [counts]',
              min=0.0, max=1023.0),
    ParamSpec('current_a_per_count', limits.CURRENT_A_PER_COUNT,
              'current-sensor gain [A per ADC count] (ACS712-5A at 5 V: 0.0264)',
              min=-10.0, max=10.0),
    ParamSpec('max_frequency_hz', limits.MAX_FREQUENCY_HZ,
              "flap commands above this frequency are rejected [Hz] (default: the firmware's "
              'own limit; above it the device NACKs them and stops the motors); tunable: '
              'lowered, or raised back up to its start-up value', min=0.01, max=65.0,
              read_only=False),
    ParamSpec('max_duty', 0.95, 'motors are stopped if the device reports a larger |duty|; '
              'tunable: lowered, or raised back up to its start-up value', min=0.01,
              max=limits.MAX_DUTY, read_only=False),
    ParamSpec('max_ramp_rate_hz_per_s', flap_rules.DEFAULT_MAX_RAMP_RATE_HZ_PER_S,
              'flap commands changing frequency faster than this are rejected [Hz/s]; tunable: '
              'lowered, or raised back up to its start-up value', min=0.01, max=1000.0,
              read_only=False),
    ParamSpec('heartbeat_period_s', 0.1, f'heartbeat period (firmware watchdog: '
              f'{limits.WATCHDOG_S * 1e3:g} ms) [s]', min=0.01, max=0.25),
    ParamSpec('silence_timeout_s', 0.5, 'no frame for this long: LINK_TIMEOUT, reconnect [s]',
              min=0.05, max=10.0),
    ParamSpec('realtime_priority', 0, 'SCHED_FIFO priority of the serial reader thread '
              '(0: normal scheduling; needs CAP_SYS_NICE or an rtprio limit)', min=0, max=99),
    ParamSpec('kworker_priority', -1, 'SCHED_FIFO priority of the kernel threads that move '
              'serial bytes to the reader (kworker/u*, batwing_common.kworkers; machine-wide, '
              'put back at exit): -1: realtime_priority + 5 when realtime_priority > 0, else '
              'untouched; 0: untouched', min=-1, max=99),
    ParamSpec('status_rate_hz', 10.0, 'RigStatus publishing rate [Hz]', min=1.0, max=50.0),
    ParamSpec('command_rate_hz', 50.0, 'flap commands are forwarded to the device at most this '
              'often; faster ones are coalesced (the latest wins, counted in /diagnostics) '
              '[Hz]', min=1.0, max=1000.0),
    ParamSpec('samples_qos_depth', 0, 'history depth of /batwing/motor_currents (0: the shared '
              'batwing_common.qos.SAMPLES depth; about rate x 0.5 s rides out subscriber stalls '
              'at high rates)', min=0, max=100000),
    ParamSpec('rig_backend', RIG_BACKENDS[0], 'hardware-free rig used when port is empty '
              '(batwing-fake-rig --backend NAME): "python" (the firmware emulation) or "simavr" '
              '(the real firmware image in simavr on the same plant)', choices=RIG_BACKENDS),
    ParamSpec('fake_rig_args', '', 'extra command-line arguments of the hardware-free rig '
              '(batwing-fake-rig --help), used when port is empty'),
    ParamSpec('autostart', True, 'configure and activate at start-up (the lifecycle run at '
              'once; configure retried every second until it succeeds); false: the node starts '
              'unconfigured and waits for its transitions (ros2 lifecycle set, the launch file, '
              'batwing-run)'),
    ParamSpec('configure_timeout_s', 10.0, 'configure fails (port closed, unconfigured) when '
              'the device has not said hello at sample_rate_hz within this long [s]',
              min=0.5, max=600.0),
    ParamSpec('board_boot_s', 1.5, 'after opening the port, the hello is awaited this much '
              'longer than hello timeout (1 s): a board that resets when its port is opened '
              '(an Uno: DTR, then its bootloader for ~0.5-1 s) boots first; an old or clone '
              'bootloader may need 2-3 s; 0: a board that does not reset [s]',
              min=0.0, max=60.0),
    ParamSpec('plant_set', [''], 'hardware-free rig plant values KEY=VALUE (batwing-fake-rig '
              '--plant-set; PLANT.md; note: node parameters are recorded in bags)'),
)


@dataclass(frozen=True)
class DriverConfig:
    """The node's parameters, checked once."""

    port: str
    baud: int
    sample_rate_hz: int
    lowpass_cutoff_hz: float
    lowpass_order: int
    current_offset_counts: float
    current_a_per_count: float
    limits: CommandLimits
    max_duty: float
    heartbeat_period_s: float
    silence_timeout_s: float
    realtime_priority: int
    samples_qos_depth: int
    status_rate_hz: float
    fake_rig_args: tuple[str, ...]
    rig_backend: str = RIG_BACKENDS[0]
    command_rate_hz: float = 50.0
    kworker_priority: int = 0             # resolved: 0 = the kernel's workers left alone
    autostart: bool = True
    configure_timeout_s: float = 10.0
    board_boot_s: float = 1.5

    @classmethod
    def from_params(cls, v: dict[str, object]) -> DriverConfig:
        rate = int(v['sample_rate_hz'])  # type: ignore[call-overload]
        cutoff = float(v['lowpass_cutoff_hz'])  # type: ignore[arg-type]
        _check_cutoff(cutoff, rate)
        if float(v['current_a_per_count']) == 0.0:  # type: ignore[arg-type]
            raise ParameterError('current_a_per_count', 0.0, 'non-zero float in [-10, 10]')
        try:
            rig_args = tuple(shlex.split(str(v['fake_rig_args'])))
        except ValueError as exc:
            raise ParameterError('fake_rig_args', v['fake_rig_args'], f'shell words ({exc})'
                                 ) from None
        return cls(
            port=str(v['port']), baud=int(v['baud']),  # type: ignore[call-overload]
            sample_rate_hz=rate, lowpass_cutoff_hz=cutoff,
            lowpass_order=int(v['lowpass_order']),  # type: ignore[call-overload]
            current_offset_counts=float(v['current_offset_counts']),  # type: ignore[arg-type]
            current_a_per_count=float(v['current_a_per_count']),  # type: ignore[arg-type]
            limits=CommandLimits(float(v['max_frequency_hz']),  # type: ignore[arg-type]
                                 float(v['max_ramp_rate_hz_per_s'])),  # type: ignore[arg-type]
            max_duty=float(v['max_duty']),  # type: ignore[arg-type]
            heartbeat_period_s=float(v['heartbeat_period_s']),  # type: ignore[arg-type]
            silence_timeout_s=float(v['silence_timeout_s']),  # type: ignore[arg-type]
            realtime_priority=int(v['realtime_priority']),  # type: ignore[call-overload]
            samples_qos_depth=int(v['samples_qos_depth']),  # type: ignore[call-overload]
            status_rate_hz=float(v['status_rate_hz']),  # type: ignore[arg-type]
            fake_rig_args=rig_args,
            rig_backend=str(v['rig_backend']),
            command_rate_hz=float(v['command_rate_hz']),  # type: ignore[arg-type]
            autostart=bool(v.get('autostart', True)),
            configure_timeout_s=float(v.get('configure_timeout_s', 10.0)),  # type: ignore
            board_boot_s=float(v.get('board_boot_s', 1.5)),  # type: ignore[arg-type]
            kworker_priority=kworker_priority_of(
                int(v['kworker_priority']),  # type: ignore[call-overload]
                int(v['realtime_priority'])))  # type: ignore[call-overload]

    def retuned(self, changes: dict[str, object]) -> DriverConfig:
        """This config with run-time changes of the tunable parameters (the flap limits' ceiling
        is the supervisor's: MotorSupervisor.set_limits). ParameterError for a cutoff at or
        above the Nyquist frequency."""
        cutoff = float(changes.get('lowpass_cutoff_hz', self.lowpass_cutoff_hz))  # type: ignore
        _check_cutoff(cutoff, self.sample_rate_hz)
        limits = replace(
            self.limits,
            max_frequency_hz=float(changes.get('max_frequency_hz',  # type: ignore[arg-type]
                                               self.limits.max_frequency_hz)),
            max_ramp_rate_hz_per_s=float(changes.get(  # type: ignore[arg-type]
                'max_ramp_rate_hz_per_s', self.limits.max_ramp_rate_hz_per_s)))
        return replace(self, lowpass_cutoff_hz=cutoff, limits=limits,
                       max_duty=float(changes.get('max_duty', self.max_duty)))  # type: ignore


#: The highest low-pass cutoff, as a fraction of the sample rate: the filter is designed at
#: most there (node._design_filters clamps a device rate that differs from the configured one),
#: so a cutoff between it and Nyquist is refused rather than accepted and run lower.
MAX_CUTOFF_FRACTION = 0.45


def _check_cutoff(cutoff_hz: float, rate_hz: int) -> None:
    top = MAX_CUTOFF_FRACTION * rate_hz
    if cutoff_hz > top:
        raise ParameterError('lowpass_cutoff_hz', cutoff_hz,
                             f'float at most {top:g} Hz ({MAX_CUTOFF_FRACTION} x sample_rate_hz '
                             f'{rate_hz}, below its Nyquist frequency {0.5 * rate_hz} Hz: the '
                             f'highest cutoff the filter is designed at)')


#: kworker_priority -1: this far above the reader's realtime_priority (the bytes are moved before
#: the reader is woken for them)
KWORKER_ABOVE_READER = 5


def kworker_priority_of(asked: int, realtime_priority: int) -> int:
    """The kernel tty workers' SCHED_FIFO priority for ``kworker_priority`` ``asked`` (0: off)."""
    if asked >= 0:
        return asked
    return min(99, realtime_priority + KWORKER_ABOVE_READER) if realtime_priority > 0 else 0
