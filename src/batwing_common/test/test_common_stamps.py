"""batwing_common.stamps: the one stamp <-> seconds / nanoseconds conversion."""

from __future__ import annotations

from types import SimpleNamespace
import math

import numpy as np
import pytest

from batwing_common.stamps import NS_PER_S, nanoseconds, seconds, split_ns, split_s, stamp_ns, \
    stamp_s


def _stamp(sec: int, nanosec: int) -> SimpleNamespace:
    return SimpleNamespace(sec=sec, nanosec=nanosec)


def test_seconds_of_a_column_equal_the_seconds_of_each_stamp() -> None:
    """The vectorised path (analysis' arrays) gives the very floats of the scalar one."""
    rng = np.random.default_rng(7)
    sec = rng.integers(0, 2_000_000_000, 1000)
    nsec = rng.integers(0, NS_PER_S, 1000)
    col = seconds(sec.astype(np.float64), nsec.astype(np.float64))
    one = [stamp_s(_stamp(int(s), int(n))) for s, n in zip(sec, nsec)]
    assert col.tolist() == one
    assert stamp_s(_stamp(3, 500_000_000)) == 3.5


def test_nanoseconds_are_exact_and_split_back() -> None:
    for sec, nsec in ((0, 0), (1, 999_999_999), (1_766_000_000, 123_456_789), (-1, 5)):
        ns = stamp_ns(_stamp(sec, nsec))
        assert ns == sec * 10**9 + nsec == nanoseconds(sec, nsec)
        assert split_ns(ns) == (sec, nsec)
    assert split_ns(-1) == (-1, 999_999_999)     # nanosec stays in [0, 1e9)


@pytest.mark.parametrize('t', [0.0, 0.002, 1.5, 10.0 + 3 * 0.002, 1_766_512_345.123456,
                               2.9999999999, 123.9999999996])
def test_split_s_is_the_nearest_nanosecond(t: float) -> None:
    sec, nsec = split_s(t)
    assert 0 <= nsec < NS_PER_S
    # the nearest ns to the float itself: exact in integer arithmetic on the float's fraction
    frac = t - math.floor(t)
    assert abs((sec - math.floor(t)) * NS_PER_S + nsec - frac * 1e9) <= 0.5 + 1e-6
    assert abs(seconds(sec, nsec) - t) <= max(1e-9, abs(t) * 2.3e-16)


def test_split_s_carries_a_rounded_up_fraction_into_the_seconds() -> None:
    assert split_s(2.9999999999) == (3, 0)
    assert split_s(-0.25) == (-1, 750_000_000)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_split_s_refuses_a_non_finite_time(bad: float) -> None:
    with pytest.raises(ValueError, match='non-finite'):
        split_s(bad)
