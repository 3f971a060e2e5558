"""The measured twin follows the rig's orbit (issue #22 §2): where the model has two settled
orbits at the rig's frequency, the twin moves to the one whose currents match the rig's.

ROS-free, time passed in; :class:`batwing_sim.crank.MeasuredTwin` calls
:meth:`OrbitFollower.observe` once per rig sample (``measured_twin(..., {'orbit_follow':
True})``, sim_node's ``orbit_follow``). MODEL.md, "Following the rig's orbit", has the
measured figures.

1. **Cycles.** Every crossing of a whole turn by the unwrapped crank angle (interpolated
   between the two samples) ends a cycle: its frequency is 1 / its duration, and the rig's raw
   currents over it are averaged into ``bins`` bins of crank phase.
2. **Settled.** ``settle_cycles`` cycles in a row whose frequencies spread by at most
   ``rate_tol`` (relative) of their mean: the rig has settled at that frequency, rounded to
   ``quantum_hz``. Without a table for it (cached per frequency and wing parameters) the
   orbit search starts in a background thread (:func:`orbit_table`: :func:`batwing_sim.orbits.
   orbits` on ``grid`` x ``grid`` starts; the SIMD kernel releases the GIL, the table's own
   loop yields it at every step). Its result is taken at the cycle end ``ready_s`` later (in
   whole cycles at the settled frequency): a point fixed by the rig samples alone, so the
   twin's output stays a function of them (batwing-twin-replay recomputes the moves). A
   search slower than ``ready_s`` makes that sample wait (``block``, the replay's default:
   counted in ``waits``, ``wait_s``) or, in sim_node (``block`` False: never a delayed
   sample), is taken at the first cycle end after it is done (counted in ``late``). Each
   search has an ordinal (``searches`` at its start); a late one's cycle of taking (or -1,
   never: another search replaced it first) is kept in ``taken_late``, which sim_node
   publishes (:mod:`batwing_sim.live_record`), and a replay given it as ``take_at`` takes
   that search at that cycle: the replay moves the twin where the live one moved.
3. **A table per orbit**: one cycle on the orbit at a constant crank rate through
   :class:`batwing_sim.crank.CrankWing` (the twin's integrator): the state (u, u_dot) at
   ``steps`` crank phases, and the predicted currents per phase bin for each lag up to
   +-``max_lag_s`` (what batwing_analysis.orbit_check compares a bag with).
4. **Shadows.** With two orbits or more, at the next cycle end one shadow wing per orbit
   starts on it (its table's state at the present crank phase) and from then on is driven by
   the rig's measured crank exactly as the twin is (same interval, same quadratic), its
   currents predicted as the twin's are (the rig's crank rate in the motor model). A rig's
   crank is not uniform (the speed loop, saturation), and that changes the currents' shape
   more than the orbit does; the shadows see the same crank, so only the orbit differs. A
   shadow that leaves the valid domain, or two that fall onto one orbit, are seeded again.
5. **Residual** (:func:`residual`): the rig's raw currents and each shadow's, in ``bins``
   crank-phase bins averaged over the last ``evidence_cycles`` steady cycles; the RMS over the
   bins and both motors of the rig's minus a shadow's after the best gain and offset per motor
   (least squares) and the best lag of the rig behind the shadow (0..``lag_samples``
   samples). Gain and offset take up what the model gets wrong in size (K_t, efficiency, the
   rig's truth, the no-load current, sensor offsets), the lag the rig's sensor delay and RC;
   what is left is the waveform's shape, where two orbits with loads 2-3 % apart differ.
6. **The move**: the twin's orbit is the shadow nearest the twin's state (scaled distance
   (u, u_dot / omega), as :func:`batwing_sim.orbits.nearest_orbit`); if the best orbit is
   another and its residual is below ``(1 - margin)`` x the twin's orbit's, the twin's state
   is set to that shadow's, counted in ``moves``, and the evidence starts again. With one
   orbit there is nothing to choose.

**Watch only** (``choose=False``, sim_node's command schedule, issue #26 §4): steps 1-3 on the
twin's own crank (no currents, no shadows, never a move); at each cycle end ``twin_orbit`` is
the table's orbit nearest the twin's state and ``twin_distance_rad`` how near, so the
diagnostics say which orbit the twin is on (a start from rest: the one marked ``(rest)``).
"""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
import math
import queue
import threading
import time
from typing import Any, Callable

import numpy as np

from batwing_sim import monitor, motor, orbits
from batwing_sim.params import WingParams

TWO_PI = 2.0 * math.pi


class SearchThread:
    """One daemon thread that runs the submitted calls in turn, each behind a Future: what
    ``ThreadPoolExecutor(1)`` did here, except that the interpreter's exit does not wait for
    a search under way. After :meth:`shutdown` nobody takes its result, and a node's exit is
    bounded (run_node's EXIT_DEADLINE_S): a pool's worker, joined at exit, would have held a
    stopping sim_node for the rest of a search (0.5-1.5 s of CPU, more on a loaded machine)."""

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future:
        if self._closed:
            raise RuntimeError('the search thread is shut down')
        job: Future = Future()
        self._jobs.put((job, fn, args))
        return job

    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            job, fn, args = item
            if not job.set_running_or_notify_cancel():
                continue                           # cancelled while queued
            try:
                job.set_result(fn(*args))
            except BaseException as exc:  # noqa: BLE001 - the caller's result() raises it
                job.set_exception(exc)

    def shutdown(self, wait: bool = True, cancel_futures: bool = False) -> None:
        """No more jobs; the queued ones cancelled if asked; the thread ends after the job
        under way (joined if ``wait``)."""
        self._closed = True
        if cancel_futures:
            while True:
                try:
                    item = self._jobs.get_nowait()
                except queue.Empty:
                    break
                if item is not None:
                    item[0].cancel()
        self._jobs.put(None)
        if wait:
            self._thread.join()

    @property
    def thread(self) -> threading.Thread:
        return self._thread


@dataclass(frozen=True)
class FollowConfig:
    """How the twin follows the rig's orbit (module docstring)."""

    bins: int = 40                 # crank-phase bins of a cycle's currents
    settle_cycles: int = 3         # cycles of steady rate: the rig has settled
    rate_tol: float = 0.005        # relative spread of those cycles' frequencies
    table_tol: float = 0.01        # a table serves while the cycle's frequency is this close
    quantum_hz: float = 0.01       # the settled frequency rounded to this (the cache key)
    ready_s: float = 3.0           # the search's result is taken this long (in whole cycles
    #                                at the settled frequency) after it starts
    evidence_cycles: int = 3       # cycles of residuals behind a move
    margin: float = 0.3            # the best residual below (1 - margin) x the twin orbit's
    grid: int = 10                 # orbits.orbits starts: grid x grid
    steps: int = 400               # states per cycle in a table
    max_lag_s: float = 0.008       # the rig's currents may lag (or lead) the model's this much
    #                                (the orbit tables' curves: batwing_analysis.orbit_check)
    lag_samples: int = 5           # the rig's currents may lag the shadows' this many samples

    def __post_init__(self) -> None:
        ints = {'bins': (self.bins, 4), 'settle_cycles': (self.settle_cycles, 2),
                'evidence_cycles': (self.evidence_cycles, 1), 'grid': (self.grid, 2),
                'steps': (self.steps, 16), 'lag_samples': (self.lag_samples, 0)}
        for name, (v, lo) in ints.items():
            if int(v) != v or v < lo:
                raise ValueError(f'orbit follow {name} {v!r} must be an integer >= {lo}')
        for name, v in (('rate_tol', self.rate_tol), ('table_tol', self.table_tol),
                        ('quantum_hz', self.quantum_hz), ('max_lag_s', self.max_lag_s),
                        ('ready_s', self.ready_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f'orbit follow {name} {v!r} must be finite and > 0')
        if not 0.0 <= self.margin < 1.0:
            raise ValueError(f'orbit follow margin {self.margin!r} must be in [0, 1)')


@dataclass
class OrbitTable:
    """The settled orbits at one frequency, each over one cycle (module docstring, 3)."""

    frequency_hz: float
    found: dict[str, Any]          # orbits.orbits' result
    u: np.ndarray                  # (orbits, steps + 1): q2 at crank phase 2 pi k / steps
    ud: np.ndarray
    curves: np.ndarray             # (orbits, lags, 2, bins): predicted currents (upstroke,
    #                                downstroke motor) per phase bin, the orbit delayed by lag
    lags_s: np.ndarray             # those lags [s]

    @property
    def n(self) -> int:
        return len(self.u)

    def labels(self) -> list[str]:
        """A name per orbit: its index in the finder's order, the one a start from rest
        reaches marked, e.g. ['0', '1 (rest)']."""
        rest = self.found.get('rest')
        return [f'{k}{" (rest)" if k == rest else ""}' for k in range(self.n)]

    def state(self, k: int, phase_rad: float) -> tuple[float, float]:
        """Orbit k's (u, u_dot) at a crank phase (linear in the table)."""
        steps = self.u.shape[1] - 1
        x = (phase_rad % TWO_PI) / TWO_PI * steps
        i = min(int(x), steps - 1)
        f = x - i
        return (float(self.u[k, i] + f * (self.u[k, i + 1] - self.u[k, i])),
                float(self.ud[k, i] + f * (self.ud[k, i + 1] - self.ud[k, i])))

    def nearest(self, u: float, ud: float, phase_rad: float) -> tuple[int, float]:
        """The orbit nearest (u, u_dot) at that phase and the scaled distance [rad]."""
        w = TWO_PI * self.frequency_hz
        d = [math.hypot(u - a, (ud - b) / w) for a, b in
             (self.state(k, phase_rad) for k in range(self.n))]
        k = int(np.argmin(d))
        return k, float(d[k])


def orbit_table(p: WingParams, frequency_hz: float, cfg: FollowConfig = FollowConfig(),
                max_step_s: float = 0.0025, found: dict[str, Any] | None = None,
                yield_gil: bool = False) -> OrbitTable:
    """The orbits at frequency_hz (orbits.orbits unless ``found`` is given) and their tables;
    yield_gil: let other threads run at every step (a background search beside a sample
    thread)."""
    from batwing_sim.crank import CrankWing
    if found is None:
        found = orbits.orbits(p, frequency_hz, n_u=cfg.grid, n_ud=cfg.grid)
    w = TWO_PI * frequency_hz
    n, steps, bins = len(found['orbits']), cfg.steps, cfg.bins
    U = np.empty((n, steps + 1))
    V = np.empty((n, steps + 1))
    fine = np.empty((n, 2, steps))
    h = TWO_PI / w / steps
    for k, o in enumerate(found['orbits']):
        wing = CrankWing(p, max_step_s)
        wing.u, wing.ud = o['u0_rad'], o['ud0_rad_s']
        for i in range(steps + 1):
            th = i * h * w
            U[k, i], V[k, i] = wing.u, wing.ud
            if i < steps:
                sol = wing.solution(th, w, 0.0)
                c = motor.currents(p.motor, float(sol[3][0]), p.amplitude_rad * math.sin(th),
                                   w, float(sol[1][0]))
                fine[k, 0, i], fine[k, 1, i] = c.upstroke_a, c.downstroke_a
                wing.advance(th, w, 0.0, h)
                if yield_gil:
                    time.sleep(0.0)   # the GIL to a waiting sample thread at once, not in 5 ms
    # per lag (whole steps, both signs, up to cfg.max_lag_s) the binned curves of the orbit
    # delayed by it: rig(phase) = orbit(phase - lag)
    m = int(math.ceil(cfg.max_lag_s * frequency_hz * steps))
    lags = np.arange(-m, m + 1)
    which = np.minimum((np.arange(steps) * bins) // steps, bins - 1)
    count = np.bincount(which, minlength=bins).astype(float)
    curves = np.empty((n, len(lags), 2, bins))
    for k in range(n):
        for j, lag in enumerate(lags):
            shifted = np.roll(fine[k], int(lag), axis=1)
            for c in range(2):
                curves[k, j, c] = np.bincount(which, shifted[c], minlength=bins) / count
    return OrbitTable(float(frequency_hz), found, U, V, curves, lags / (frequency_hz * steps))


def residual(rig_up: np.ndarray, rig_down: np.ndarray, curves: np.ndarray) -> tuple[float, int]:
    """The smallest over lags of the RMS [A] of the rig's binned currents minus an orbit's,
    after the best gain and offset per motor (least squares; bins without rig samples, NaN,
    left out), and the index of that lag; (NaN, -1) with fewer than 4 bins.
    curves: (lags, 2, bins)."""
    ok = np.isfinite(rig_up) & np.isfinite(rig_down)
    n = int(ok.sum())
    if n < 4:
        return math.nan, -1
    y = np.stack([rig_up[ok], rig_down[ok]])                   # (2, n)
    y = y - y.mean(axis=1, keepdims=True)
    x = curves[:, :, ok]
    x = x - x.mean(axis=2, keepdims=True)                      # (lags, 2, n)
    sxx = np.einsum('lcn,lcn->lc', x, x)
    sxy = np.einsum('lcn,cn->lc', x, y)
    rss = np.einsum('cn,cn->c', y, y)[None, :] - np.where(sxx > 0.0, sxy * sxy / np.where(
        sxx > 0.0, sxx, 1.0), 0.0)
    tot = np.maximum(rss.sum(axis=1), 0.0)
    j = int(np.argmin(tot))
    return math.sqrt(float(tot[j]) / (2 * n)), j


@dataclass
class FollowState:
    """What the follower says (sim_node's /diagnostics)."""

    orbits: int = 0                # orbits at the table's frequency (0: no table yet)
    table_hz: float = math.nan     # the frequency of the table in use
    twin_orbit: int = -1           # the orbit nearest the twin's state (-1: none known)
    twin_distance_rad: float = math.nan
    best_orbit: int = -1           # the orbit the rig's currents match best
    residuals_a: tuple[float, ...] = ()   # per orbit, over the evidence cycles
    moves: int = 0                 # twin state moved to another orbit
    searches: int = 0              # orbit searches run
    search_s: float = 0.0          # the last search's duration (its thread)
    waits: int = 0                 # samples that waited for a search (block)
    late: int = 0                  # searches not done when due (not block): taken later
    wait_s: float = 0.0            # the longest such wait
    settled_cycle: int = -1        # the cycle at which the rig last settled
    moved_cycle: int = -1          # the cycle of the last move
    cycles: int = 0                # cycles seen
    labels: tuple[str, ...] = field(default_factory=tuple)

    def values(self) -> dict[str, str]:
        """Diagnostic key-values."""
        out = {'orbit_follow_orbits': str(self.orbits),
               'orbit_follow_table_hz': f'{self.table_hz:.3f}',
               'orbit_twin': (self.labels[self.twin_orbit] if 0 <= self.twin_orbit <
                              len(self.labels) else 'unknown'),
               'orbit_rig_best': (self.labels[self.best_orbit] if 0 <= self.best_orbit <
                                  len(self.labels) else 'unknown'),
               'orbit_moves': str(self.moves), 'orbit_searches': str(self.searches),
               'orbit_search_s': f'{self.search_s:.3f}',
               'orbit_search_waits': str(self.waits),
               'orbit_search_late': str(self.late)}
        for k, r in enumerate(self.residuals_a):
            out[f'orbit_{k}_residual_a'] = f'{r:.4f}'
        out['orbit_twin_distance_rad'] = f'{self.twin_distance_rad:.5f}'
        return out


_WARM = False


def warm_up(params: WingParams) -> None:
    """Load the search's kernels (numba's cache: ~1.5 s, the GIL held) once per process, in
    line: a background search must not do it beside the sample thread."""
    global _WARM
    if not _WARM:
        orbit_table(params, 2.0, FollowConfig(steps=16),
                    found=orbits.orbits(params, 2.0, n_u=2, n_ud=1, settle=2, record=1))
        _WARM = True


class OrbitFollower:
    """Per rig sample: cycles, settling, the orbit search, residuals, moves (module doc)."""

    def __init__(self, params: WingParams, cfg: FollowConfig = FollowConfig(),
                 max_step_s: float = 0.0025, background: bool = True,
                 stops: Any = None, choose: bool = True) -> None:
        self.cfg = cfg
        #: False: watch only (module docstring): which orbit the twin is on, never a move
        self.choose = bool(choose)
        #: a search not done when due: True waits for it (the output a function of the rig
        #: samples: batwing-twin-replay, tests); False (sim_node) takes it at the first cycle
        #: end after it is done, counted in ``late`` and kept in ``taken_late``
        self.block = True
        #: live (block False): search ordinal -> the cycle a late search was taken at, -1
        #: never (replaced first); a replay's ``take_at`` is that record of the live run
        self.taken_late: dict[int, int] = {}
        self.take_at: dict[int, int] = {}
        self._late_open: set[int] = set()
        self.stops = stops              # the twin's end stops (crank.EndStops): the shadows'
        self.params = params
        self.max_step_s = float(max_step_s)
        self.state = FollowState()
        self._background = bool(background)
        self._pool: SearchThread | None = None     # started with the first rig sample
        self._cache: dict[tuple, OrbitTable] = {}
        #: (key, the search or its table, the cycle it is due at, its ordinal)
        self._pending: tuple[tuple, Future | OrbitTable, int, int] | None = None
        self.table: OrbitTable | None = None
        self._evidence: deque[np.ndarray] = deque(maxlen=cfg.evidence_cycles)
        self._freqs: deque[float] = deque(maxlen=cfg.settle_cycles)
        self.reset()
        if self._background:
            warm_up(params)

    def reset(self) -> None:
        """Forget the cycle in progress (a restart of the wing from rest); tables kept."""
        self._turn: int | None = None
        self._t_turn = 0.0
        self._prev = (0.0, 0.0)
        b = self.cfg.bins
        self._sum = np.zeros((2, b))
        self._cnt = np.zeros(b)
        self._freqs.clear()
        self._evidence.clear()
        self._drop_shadows()

    def _drop_shadows(self) -> None:
        self._shadows: list[Any] | None = None
        self._hist_n = 0
        self._evidence.clear()

    def set_params(self, params: WingParams) -> None:
        """New wing parameters: the table goes (the next steady cycle searches again)."""
        self.params = params
        self.forget()

    def forget(self) -> None:
        """No table, no orbit known (the rig left the table's frequency, or stopped)."""
        self.table = None
        self._drop_shadows()
        s = self.state
        s.orbits, s.best_orbit, s.twin_orbit, s.residuals_a = 0, -1, -1, ()
        s.table_hz = s.twin_distance_rad = math.nan

    def close(self) -> None:
        """Stop the search thread (a search under way finishes first, in the background)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._background = False       # a later search (none in a node) runs in line
        if self._pending is not None and isinstance(self._pending[1], Future):
            self._pending = None

    def _start_pool(self) -> None:
        self._pool = SearchThread('orbit_search')

    # -- the search
    def _key(self, f_hz: float) -> tuple:
        q = self.cfg.quantum_hz
        return (round(round(f_hz / q) * q, 9), self.params.vector().tobytes())

    def _search(self, f_hz: float, params: WingParams) -> tuple[OrbitTable, float]:
        t0 = time.perf_counter()
        tab = orbit_table(params, f_hz, self.cfg, self.max_step_s,
                          yield_gil=self._background)
        return tab, time.perf_counter() - t0

    def _request(self, f_hz: float) -> None:
        key = self._key(f_hz)
        if self._pending is not None and self._pending[0] == key:
            return
        if key in self._cache:
            self._use(self._cache[key])
            return
        self._supersede()
        self.state.searches += 1
        k = self.state.searches
        due = self.state.cycles + math.ceil(self.cfg.ready_s * f_hz - 1e-9)
        if self._pool is None:         # background=False: in line (a test's reference)
            tab, dt = self._search(key[0], self.params)
            self.state.search_s = dt
            self._pending = (key, tab, due, k)
        else:
            self._pending = (key, self._pool.submit(self._search, key[0], self.params), due, k)

    def _supersede(self) -> None:
        """A new search replaces the pending one: a late one is never taken (recorded), a
        queued one is cancelled (the search thread goes on to the new one)."""
        if self._pending is None:
            return
        _, job, _, k = self._pending
        if k in self._late_open:
            self._late_open.discard(k)
            self.taken_late[k] = -1
        if isinstance(job, Future):
            job.cancel()
        self._pending = None

    def _collect(self) -> None:
        if self._pending is None:
            return
        key, job, due, k = self._pending
        due = self.take_at.get(k, due)        # a replay: when the live twin took it
        if due < 0 or self.state.cycles < due:
            return
        if isinstance(job, Future):
            if not job.done():
                if not self.block:          # live: never a delayed sample; said, counted
                    if k not in self._late_open:
                        self._late_open.add(k)
                        self.state.late += 1
                    return
                t0 = time.perf_counter()
                job.result()
                self.state.waits += 1
                self.state.wait_s = max(self.state.wait_s, time.perf_counter() - t0)
            tab, dt = job.result()
            self.state.search_s = dt
        else:
            tab = job
        if k in self._late_open:
            self._late_open.discard(k)
            self.taken_late[k] = self.state.cycles
        self._pending = None
        self._cache[key] = tab
        self._use(tab)

    def _use(self, tab: OrbitTable) -> None:
        self.table = tab
        s = self.state
        s.orbits, s.table_hz, s.labels = tab.n, tab.frequency_hz, tuple(tab.labels())

    # -- per sample
    def observe(self, t_s: float, theta: float, omega: float, alpha: float, h: float,
                up_a: float, down_a: float, u: float, ud: float) -> tuple[float, float] | None:
        """One rig sample: its time, the crank's unwrapped angle, rate and acceleration there,
        the interval h [s] the twin was advanced over to it along that quadratic (0: a
        restart), the rig's raw currents and the twin's state after it; a new twin state (a
        move) or None."""
        turn = math.floor(theta / TWO_PI)
        prev, self._prev = self._prev, (t_s, theta)
        if self._background and self._pool is None:
            self._start_pool()
        if self._shadows is not None:
            self._advance_shadows(theta, omega, alpha, h)
        if self._turn is None:
            self._turn, self._t_turn = turn, t_s
            return None
        out = None
        if turn != self._turn:
            # the crossing of the whole turn, interpolated between the two samples
            t0, th0 = prev
            cross = t_s if theta == th0 else t0 + (turn * TWO_PI - th0) / (theta - th0) * (
                t_s - t0)
            if turn == self._turn + 1:
                out = self._cycle_end(cross - self._t_turn, theta, omega, u, ud)
            else:                           # the crank went back or skipped a turn
                self._freqs.clear()
                self._evidence.clear()
            self._turn, self._t_turn = turn, cross
            self._sum[:] = 0.0
            self._cnt[:] = 0.0
            if self._shadows is not None:
                self._ssum[:] = 0.0
        lags = self.cfg.lag_samples + 1
        if math.isfinite(up_a) and math.isfinite(down_a) and (
                self._shadows is None or self._hist_n >= lags):
            b = min(int((theta / TWO_PI - turn) * self.cfg.bins), self.cfg.bins - 1)
            self._sum[0, b] += up_a
            self._sum[1, b] += down_a
            self._cnt[b] += 1.0
            if self._shadows is not None:
                self._ssum[:, :, :, b] += self._hist
        return out

    # -- the shadows: one wing per orbit, driven by the rig's crank as the twin is
    def _start_shadows(self, tab: OrbitTable, phase: float) -> None:
        from batwing_sim.crank import CrankWing
        self._shadows = []
        for k in range(tab.n):
            w = CrankWing(self.params, self.max_step_s, self.stops)
            w.u, w.ud = tab.state(k, phase)
            self._shadows.append(w)
        lags, bins = self.cfg.lag_samples + 1, self.cfg.bins
        self._hist = np.zeros((tab.n, lags, 2))      # [:, d]: the currents d samples ago
        self._ssum = np.zeros((tab.n, lags, 2, bins))
        self._hist_n = 0
        self._evidence.clear()
        self._sum[:] = 0.0
        self._cnt[:] = 0.0

    def _advance_shadows(self, theta: float, omega: float, alpha: float, h: float) -> None:
        p = self.params
        hist = self._hist
        hist[:, 1:] = hist[:, :-1].copy()
        phase = theta % TWO_PI
        for k, w in enumerate(self._shadows or ()):
            if h > 0.0:
                w.advance(theta - omega * h + 0.5 * alpha * h * h, omega - alpha * h, alpha, h)
            if not (w.finite and monitor.in_domain(p, w.u)):
                self._drop_shadows()          # seeded again from the table at a cycle end
                return
            sol = w.solution(theta, omega, alpha)
            c = motor.currents(p.motor, float(sol[3][0]), p.amplitude_rad * math.sin(phase),
                               omega, float(sol[1][0]))
            hist[k, 0, 0], hist[k, 0, 1] = c.upstroke_a, c.downstroke_a
        self._hist_n += 1

    def _cycle_end(self, dur: float, theta: float, omega: float, u: float, ud: float
                   ) -> tuple[float, float] | None:
        cfg, s = self.cfg, self.state
        s.cycles += 1
        if dur > 0.0:
            self._freqs.append(1.0 / dur)
        if self._shadows is not None:
            with np.errstate(invalid='ignore', divide='ignore'):
                self._evidence.append((self._sum / self._cnt, self._ssum / self._cnt))
        self._collect()
        f = float(np.mean(self._freqs)) if self._freqs else math.nan
        steady = (len(self._freqs) == cfg.settle_cycles and
                  (max(self._freqs) - min(self._freqs)) <= cfg.rate_tol * f)
        if not steady:                         # one cycle off the rate (a glitch, a step)
            self._evidence.clear()             # spoils the evidence, not the table
        tab = self.table
        if tab is not None and not abs(f - tab.frequency_hz) <= cfg.table_tol * f:
            self.forget()                      # the rig left the table's frequency
            tab = None
        if steady and tab is None:
            if self._pending is None or self._pending[0] != self._key(f):
                s.settled_cycle = s.cycles
            self._request(f)
            tab = self.table
        if tab is None:
            return None
        phase = theta % TWO_PI
        if tab.n < 2 or not self.choose:
            s.twin_orbit, s.twin_distance_rad = tab.nearest(u, ud, phase)
            s.best_orbit = 0 if tab.n < 2 else -1
            return None
        sh = self._shadows
        w = max(abs(omega), 1e-9)
        if sh is not None and min(math.hypot(a.u - b.u, (a.ud - b.ud) / w)
                                  for i, a in enumerate(sh) for b in sh[i + 1:]) < 1e-3:
            sh = None                         # two shadows fell onto one orbit: seed again
        if sh is None:
            self._start_shadows(tab, phase)
            s.twin_orbit, s.twin_distance_rad = tab.nearest(u, ud, phase)
            return None
        d = [math.hypot(u - a.u, (ud - a.ud) / w) for a in sh]
        s.twin_orbit = int(np.argmin(d))
        s.twin_distance_rad = float(d[s.twin_orbit])
        if len(self._evidence) < cfg.evidence_cycles:
            return None
        with np.errstate(invalid='ignore'):
            rig = np.nanmean(np.array([e[0] for e in self._evidence]), axis=0)
            pred = np.nanmean(np.array([e[1] for e in self._evidence]), axis=0)
        R = np.array([residual(rig[0], rig[1], pred[k])[0] for k in range(tab.n)])
        s.residuals_a = tuple(float(r) for r in R)
        if not np.all(np.isfinite(R)):
            return None
        best = int(np.argmin(R))
        s.best_orbit = best
        cur = s.twin_orbit
        if best == cur or not R[best] < (1.0 - cfg.margin) * R[cur]:
            return None
        s.moves += 1
        s.moved_cycle = s.cycles
        s.twin_orbit, s.twin_distance_rad = best, 0.0
        self._evidence.clear()
        return sh[best].u, sh[best].ud


class CommandWatch:
    """Which settled orbit the command-schedule twin (:class:`batwing_sim.twin.Twin`) is on: an
    :class:`OrbitFollower` watching only (module docstring), fed the schedule's own crank and
    the twin's fold per sample. A new twin (a restart, a fallback from the measured drive)
    starts its cycles again; a stopped schedule forgets the orbit."""

    def __init__(self, params: WingParams, max_step_s: float, stops: Any = None,
                 cfg: FollowConfig = FollowConfig(), background: bool = True) -> None:
        self.follower = OrbitFollower(params, cfg, max_step_s, background, stops,
                                      choose=False)
        self.follower.block = False     # live: a search not done when due is taken later
        self._twin: Any = None
        self._stopped = True

    @property
    def state(self) -> FollowState:
        return self.follower.state

    def observe(self, twin: Any, t_s: float, sample: Any) -> None:
        """The twin's sample at t_s (its schedule's time)."""
        f = self.follower
        if twin is not self._twin:
            self._twin = twin
            f.reset()
        hz = twin.schedule.frequency(t_s)
        if not hz > 0.0:
            if not self._stopped:
                self._stopped = True
                f.forget()
                f.reset()
            return
        self._stopped = False
        f.observe(t_s, twin.schedule.phase(t_s), TWO_PI * hz, 0.0, 0.0, math.nan, math.nan,
                  float(sample.q[1]), float(sample.qd[1]))

    def set_params(self, params: WingParams) -> None:
        self.follower.set_params(params)

    def close(self) -> None:
        self.follower.close()
