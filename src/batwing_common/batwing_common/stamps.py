"""Header stamps <-> seconds and nanoseconds: the one conversion of every package (ROS-free).

A *stamp* here is anything with ``sec`` and ``nanosec`` (builtin_interfaces/Time of rclpy, the
same type as rosbags deserialises it, or a stand-in): no message type is imported, so a
library, a bag reader and a test use it alike; a ``conversions.py`` builds its ``Time`` from
:func:`split_s` / :func:`split_ns`.

Seconds are ``sec + nanosec * 1e-9``, written once in :func:`seconds`, which takes numpy arrays
as well: a stamp converted one by one and a column of stamps converted at once give the same
floats.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, TypeVar

NS_PER_S = 1_000_000_000

_T = TypeVar('_T')


class Stamp(Protocol):
    """builtin_interfaces/Time as this module reads it."""

    sec: int
    nanosec: int


def seconds(sec: _T, nanosec: _T) -> _T:
    """``sec + nanosec * 1e-9``: ints, floats or numpy arrays (element by element)."""
    return sec + nanosec * 1e-9  # type: ignore[operator, return-value]


def stamp_s(stamp: Stamp | Any) -> float:
    """A stamp as float seconds."""
    return seconds(stamp.sec, stamp.nanosec)


def nanoseconds(sec: int, nanosec: int) -> int:
    """(sec, nanosec) as integer nanoseconds (exact)."""
    return int(sec) * NS_PER_S + int(nanosec)


def stamp_ns(stamp: Stamp | Any) -> int:
    """A stamp as integer nanoseconds (exact)."""
    return nanoseconds(stamp.sec, stamp.nanosec)


def split_ns(t_ns: int) -> tuple[int, int]:
    """Integer nanoseconds as (sec, nanosec), 0 <= nanosec < 1e9 (exact; sec < 0 before 0)."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def split_s(t_s: float) -> tuple[int, int]:
    """Float seconds as (sec, nanosec): the nanosecond nearest to ``t_s``, 0 <= nanosec < 1e9.

    The fraction is taken before scaling (``t_s - floor(t_s)`` is exact), so a wall-clock time
    (~1.7e9 s) keeps the float's own resolution instead of losing ~100 ns to ``t_s * 1e9``.
    A NaN or infinite time raises ValueError naming it."""
    if not math.isfinite(t_s):
        raise ValueError(f'stamp of a non-finite time {t_s!r} s')
    sec = math.floor(t_s)
    nanosec = int(round((t_s - sec) * 1e9))
    if nanosec >= NS_PER_S:
        sec, nanosec = sec + 1, nanosec - NS_PER_S
    return int(sec), nanosec


__all__ = ['NS_PER_S', 'Stamp', 'nanoseconds', 'seconds', 'split_ns', 'split_s', 'stamp_ns',
           'stamp_s']
