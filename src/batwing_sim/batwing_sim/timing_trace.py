"""Where a measured twin sample's latency goes: a per-sample timing trace, ROS-free.

sim_node (``timing_trace_path``, measured drive) adds one row per twin sample it publishes:

- ``received_ns``: the rig sample's arrival at sim_node (DDS ``received_timestamp``, system
  clock);
- ``taken_ns``: when the rig-drive thread took it from its wait set;
- ``stepped_ns``: when the twin's sample was computed and its five messages encoded, before
  the first publish;
- ``published_ns``: when the last of the twin's five messages was out;
- ``cpu_ns``: the rig-drive thread's CPU time from taking it to that point;
- ``step_cpu_ns``: the part of it up to ``stepped_ns`` (the model step and the encoding; the
  rest is the five publishes).

``published - received`` is #21's ``twin_after_rig`` for that sample. ``taken - received`` is
how long it waited for the thread, which was busy with the sample before or not running.
``(published - taken) - cpu`` is the time the thread was off its core or waiting for the GIL
while it worked on the sample; ``published - stepped`` the five publishes (DDS writes to every
reader process). :func:`summarize` gives their percentiles, and checks whether
the slowest samples' arrivals bunch at one phase of a 10 Hz, 2 Hz or 1 Hz clock. An event at
that rate in the graph (a status topic, a timer) then delays them. Found that way: sim_node's
executor wake-ups for rig_status (10 Hz), which took the GIL from the rig-drive thread.

    python -m batwing_sim.timing_trace TRACE.npy      # the summary as JSON
"""

from __future__ import annotations

import json
import math
import sys
from typing import Sequence

import numpy as np

FIELDS = ('received_ns', 'taken_ns', 'stepped_ns', 'published_ns', 'cpu_ns', 'step_cpu_ns')
#: rows kept at the most (33 minutes at 500 Hz, 32 MB); later samples are counted, not kept
CAPACITY = 1_000_000
#: the rates whose phase the slowest samples are checked for bunching [Hz]
RATES_HZ = (10.0, 2.0, 1.0)


class SampleTrace:
    """Rows of :data:`FIELDS`, in a preallocated array (adding one costs about a microsecond)."""

    def __init__(self, capacity: int = CAPACITY) -> None:
        self._rows = np.zeros((int(capacity), len(FIELDS)), dtype=np.int64)
        self.n = 0
        self.dropped = 0

    def add(self, received_ns: int, taken_ns: int, stepped_ns: int, published_ns: int,
            cpu_ns: int, step_cpu_ns: int) -> None:
        if self.n >= len(self._rows):
            self.dropped += 1
            return
        self._rows[self.n] = (received_ns, taken_ns, stepped_ns, published_ns, cpu_ns,
                              step_cpu_ns)
        self.n += 1

    def array(self) -> np.ndarray:
        return self._rows[:self.n]

    def save(self, path: str) -> str:
        """Write the rows as ``.npy`` (:func:`trace_file`); the path written."""
        out = trace_file(path)
        np.save(out, self.array())
        return out


def trace_file(path: str) -> str:
    """The file a trace asked for at ``path`` is written to: numpy adds ``.npy`` if missing."""
    return path if path.endswith('.npy') else path + '.npy'


def _percentiles_us(x: np.ndarray) -> dict[str, float]:
    if not len(x):
        return {}
    q = np.percentile(x, [50, 90, 99]) * 1e-3
    return {'p50_us': round(float(q[0]), 1), 'p90_us': round(float(q[1]), 1),
            'p99_us': round(float(q[2]), 1), 'max_us': round(float(x.max()) * 1e-3, 1)}


def _mean_us(x: np.ndarray) -> float | None:
    return round(float(np.mean(x)) * 1e-3, 1) if len(x) else None


def bunching(times_ns: np.ndarray, rate_hz: float) -> float:
    """The Rayleigh statistic R of the times' phases on a clock of ``rate_hz`` (0: spread
    evenly, 1: all at one phase; about 1/sqrt(n) for n times at random)."""
    if not len(times_ns):
        return 0.0
    period_ns = 1e9 / rate_hz
    phase = 2.0 * math.pi * np.mod(times_ns.astype(np.float64), period_ns) / period_ns
    return float(abs(np.mean(np.exp(1j * phase))))


def summarize(rows: np.ndarray, skip_s: float = 1.0, slow_quantile: float = 0.99) -> dict:
    """Percentiles of the latency and its parts, the share over 1 ms, and the bunching of the
    slowest samples (above ``slow_quantile``) at :data:`RATES_HZ`. The first ``skip_s`` of
    the trace (start-up) is left out."""
    rows = np.asarray(rows, dtype=np.int64)
    if rows.ndim != 2 or rows.shape[1] != len(FIELDS):
        raise ValueError(f'a timing trace has rows of {len(FIELDS)} fields {FIELDS}, '
                         f'not shape {rows.shape}')
    if len(rows):
        rows = rows[rows[:, 0] >= rows[0, 0] + int(skip_s * 1e9)]
    received, taken, stepped, published, cpu, step_cpu = (rows[:, i]
                                                          for i in range(len(FIELDS)))
    latency = published - received
    out: dict = {'samples': int(len(rows)),
                 'latency': _percentiles_us(latency),
                 'wait_for_thread': _percentiles_us(taken - received),
                 'work': _percentiles_us(published - taken),
                 'cpu': _percentiles_us(cpu),
                 'off_cpu': _percentiles_us((published - taken) - cpu),
                 'step': _percentiles_us(stepped - taken),
                 'step_cpu': _percentiles_us(step_cpu),
                 'publish': _percentiles_us(published - stepped),
                 'publish_cpu': _percentiles_us(cpu - step_cpu)}
    if not len(rows):
        return out
    out['over_1ms_percent'] = round(float(np.mean(latency > 1_000_000)) * 100.0, 3)
    slow = latency > np.quantile(latency, slow_quantile)
    n_slow = int(slow.sum())
    out['slowest'] = {
        'samples': n_slow,
        'mean_wait_us': _mean_us((taken - received)[slow]),
        'mean_off_cpu_us': _mean_us(((published - taken) - cpu)[slow]),
        'mean_step_cpu_us': _mean_us(step_cpu[slow]),
        'mean_publish_cpu_us': _mean_us((cpu - step_cpu)[slow]),
        'bunching_r': {f'{r:g}_hz': round(bunching(received[slow], r), 3) for r in RATES_HZ},
        'bunching_r_at_random': round(1.0 / math.sqrt(max(n_slow, 1)), 3)}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 1:
        print('usage: python -m batwing_sim.timing_trace TRACE.npy', file=sys.stderr)
        return 2
    try:
        rows = np.load(args[0])
        print(json.dumps(summarize(rows)))
    except (OSError, ValueError) as exc:
        print(f'timing_trace: {args[0]}: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
