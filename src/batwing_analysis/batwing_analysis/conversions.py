"""Messages <-> analysis values. With node.py, the only module that imports message types."""

from __future__ import annotations

import math
from typing import Sequence

from builtin_interfaces.msg import Time
import numpy as np
from numpy.typing import NDArray

from batwing_common import currents_cdr
from batwing_common.stamps import seconds, split_s
from batwing_common.stamps import stamp_s as _stamp_s
from batwing_msgs.msg import CycleComparison, MotorCurrents, ReturnMap

from batwing_analysis.return_map import CycleFigures, ReturnMapFigures


def stamp_s(stamp: Time) -> float:
    """A builtin_interfaces/Time as float seconds (batwing_common.stamps)."""
    return _stamp_s(stamp)


def time_msg(t_s: float) -> Time:
    """Float seconds as builtin_interfaces/Time (batwing_common.stamps.split_s); a time
    before 0 is 0."""
    sec, nanosec = split_s(max(t_s, 0.0))
    return Time(sec=sec, nanosec=nanosec)


_ARRAY_KEYS = ('upstroke', 'downstroke', 'seq', 'phase')


def _arrays(rows: list[tuple]) -> dict[str, NDArray[np.float64]]:
    """Rows (stamp sec, nanosec, upstroke, downstroke, seq, phase) as the analysis' arrays; the
    stamps in seconds element by element (batwing_common.stamps.seconds: the same floats as
    stamp by stamp)."""
    a = np.array(rows, dtype=np.float64).reshape(len(rows), 6)
    out = {'t': seconds(a[:, 0], a[:, 1])}
    out.update({k: a[:, 2 + i].copy() for i, k in enumerate(_ARRAY_KEYS)})
    return out


def currents_arrays(msgs: Sequence[MotorCurrents]) -> dict[str, NDArray[np.float64]]:
    """Arrays of stamps [s], seq, raw currents [A] and flap phase [rad] of MotorCurrents."""
    return _arrays([(m.header.stamp.sec, m.header.stamp.nanosec, m.upstroke_raw_a,
                     m.downstroke_raw_a, m.seq, m.flap_phase_rad) for m in msgs])


def currents_arrays_cdr(raws: Sequence[bytes]) -> dict[str, NDArray[np.float64]]:
    """:func:`currents_arrays` of serialised MotorCurrents (as the node takes them: no message
    objects; batwing_common.currents_cdr). A malformed one raises CdrError (a ValueError)."""
    rows = []
    for sec, nsec, f in map(currents_cdr.read, raws):
        rows.append((sec, nsec, f.upstroke_raw_a, f.downstroke_raw_a, f.seq, f.flap_phase_rad))
    return _arrays(rows)


def lowpass_cdr(src: bytes, up_f: float, down_f: float, cutoff_hz: float, order: int) -> bytes:
    """:func:`lowpass_message` of a serialised sample, serialised (for ``publish(bytes)``)."""
    return currents_cdr.with_filtered(src, up_f, down_f, cutoff_hz, order)


def lowpass_message(src: MotorCurrents, up_f: float, down_f: float, cutoff_hz: float,
                    order: int) -> MotorCurrents:
    """The input sample with the analysis filter's output in the *_filtered_a fields."""
    out = MotorCurrents()
    out.header = src.header
    out.source = src.source
    out.seq = src.seq
    out.device_time_s = src.device_time_s
    out.upstroke_raw_a = src.upstroke_raw_a
    out.downstroke_raw_a = src.downstroke_raw_a
    out.upstroke_filtered_a = up_f
    out.downstroke_filtered_a = down_f
    out.filter_cutoff_hz = cutoff_hz
    out.filter_order = order
    out.motor_duty = src.motor_duty
    out.flap_phase_rad = src.flap_phase_rad
    return out


#: float seconds -> its Time message: the recent peaks of a map recur in the next ones
#: (the window moves by one peak), so the live node builds each peak's Time once (issue #23)
_TIMES: dict[float, Time] = {}
_TIMES_MAX = 20000


def _peak_times(t: NDArray[np.float64]) -> list[Time]:
    """``[time_msg(x) for x in t]``, each Time built once per distinct time (a message's
    list is converted to C at its publish; a shared Time is never changed)."""
    cache = _TIMES
    if len(cache) > _TIMES_MAX:
        cache.clear()
    out = []
    for x in t.tolist():
        m = cache.get(x)
        if m is None:
            m = cache[x] = time_msg(x)
        out.append(m)
    return out


def return_map_message(signal: str, unit: str, times_s: NDArray[np.float64],
                       values: NDArray[np.float64], fig: ReturnMapFigures,
                       recent: int, stroke: str = '',
                       section_phase_rad: float = math.nan) -> ReturnMap:
    """ReturnMap of one signal and stroke: the recent peaks, their pairs and the figures."""
    t = times_s[-recent:]
    v = values[-recent:]
    msg = ReturnMap()
    msg.signal = signal
    msg.unit = unit
    msg.stroke = stroke
    msg.section_phase_rad = float(section_phase_rad) if stroke == 'section' else math.nan
    msg.peak_values = v.tolist()
    msg.peak_times = _peak_times(t)
    msg.peak_n = v[:-1].tolist()
    msg.peak_n1 = v[1:].tolist()
    msg.peak_count = fig.peak_count
    msg.mean = fig.mean
    msg.spread = fig.spread
    msg.diagonal_distance = _f(fig.diagonal_distance)
    msg.fixed_point_slope = _f(fig.fixed_point_slope)
    msg.settled = fig.settled
    msg.settling_time_s = _f(fig.settling_time_s)
    msg.period = int(fig.period)
    msg.branch_means = [float(x) for x in fig.branch_means]
    msg.branch_spreads = [float(x) for x in fig.branch_spreads]
    msg.branch_slopes = [float(x) for x in fig.branch_slopes]
    msg.first_half_mean = _f(fig.first_half_mean)
    msg.second_half_mean = _f(fig.second_half_mean)
    msg.first_half_spread = _f(fig.first_half_spread)
    msg.second_half_spread = _f(fig.second_half_spread)
    msg.cycle_frequency_hz = _f(fig.cycle_frequency_hz)
    return msg


def comparison_message(signal: str, c: CycleFigures) -> CycleComparison:
    msg = CycleComparison()
    msg.signal = signal
    msg.cycle_start_s = c.cycle_start_s
    msg.cycle_period_s = c.cycle_period_s
    msg.phase_lag_s = c.phase_lag_s
    msg.phase_lag_rad = c.phase_lag_rad
    msg.amplitude_ratio = _f(c.amplitude_ratio)
    msg.rig_mean_a = c.rig_mean_a
    msg.twin_mean_a = c.twin_mean_a
    msg.rms_difference_a = _f(c.rms_difference_a)
    msg.correlation = _f(c.correlation)
    msg.waveform_basis = c.waveform_basis
    msg.waveform_points = int(c.waveform_points)
    return msg


def return_map_peaks(msg: ReturnMap) -> tuple[str, str, float, float, int]:
    """(signal, stroke, time [s], value, peak_count) of the newest peak a ReturnMap announces."""
    if not msg.peak_values:
        return msg.signal, msg.stroke, math.nan, math.nan, msg.peak_count
    return (msg.signal, msg.stroke, stamp_s(msg.peak_times[-1]), msg.peak_values[-1],
            msg.peak_count)


def _f(x: float) -> float:
    return float(x)
