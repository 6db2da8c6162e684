"""Restarts: where each starts, and running them on the machine's cores.

Restart 0 starts from the given vector (the file's initial values or
``--init``).  Restart k >= 1 draws, from ``numpy.random.default_rng([seed,
k, ...])``, each free component of a parameter declared with ``init in
[LO, HI]`` uniformly from that interval, and each other bounded, free
component uniformly within ``spread`` x its range width of the given value,
inside the range (``RESTART_SPREAD`` = 0.15 for ``adelta fit``), or from
the whole range with ``spread=None`` (``adelta bench``: the paper's
protocol).  A size (a range inside (0, inf), such as a radius or a stroke
width) is drawn the same way in its logarithm (within ``spread`` x
``log(hi / lo)`` of ``log(value)``): within a factor of the given value,
never near the bottom of a range that spans decades.  Unbounded and frozen
components keep the given value.

Why sizes by a factor: ``corpus/celtic_knot.adsl``'s stroke width is
0.008 in [0.001, 0.05]; drawn within 15% of the range (0.0074) it fell to
0.0015-0.004 in four of eight restarts, sub-pixel strokes at 320x320 that
draw almost nothing and give the fit no edge to move: exactly the four
restarts of the knot6 check that never improved on their start (0.19,
about a blank canvas).  Drawn in its logarithm it stays within 0.55x-1.8x
of 0.008.

Why draw near the start by default: a range says what a value may be, not
where a good image is, and most points of a wide box are images with
nothing in common with the target (a ring's centre anywhere on the canvas,
its radius anywhere from 0.03 to 0.4); the file's values (or ``--init``)
are the author's layout.  Draws within 15% of each range keep a restart's
picture recognisably that layout while moving every edge by many pixels
(0.15 of a [0, 1] centre range is 15% of the image), so restarts explore
near it instead of far from it.  Measured (before sizes were drawn in
their logarithm) on ``corpus/ring.adsl`` and
``corpus/ellipse_ring.adsl`` against their generated targets (the
constant was chosen before either run; 96x96, 200 iterations, 15
restarts k >= 1 over seeds 0-4), median final L2 drawn from the ranges
-> near the start: ring 0.0718 -> 0.0019 (restarts below 0.006: 3 -> 13
of 15; best 0.0015 -> 0.0014), ellipse_ring 0.0221 -> 0.0104 (at the
best, about 0.0103: 3 -> 10 of 15).  Both files' values are close to
their targets (restart 0 alone ends at 0.0015 and 0.0103), so this shows
that restarts near a good layout keep its advantage; where the layout is
far off, draws near it explore less than draws from the ranges: say where
to look with ``init in`` per parameter, or start elsewhere with
``--init``.  Each restart also has its own
noise seed and SPSA generator (``optimize.restart_seeds``), so a restart's
path depends only on (seed, k, inputs), never on which process ran it or
when: the same seed and inputs give the same results, collected and sorted
by restart index.

With one restart, or ``jobs=1``, restarts run in this process, one after
the other.  Otherwise they run in a ``ProcessPoolExecutor`` (spawn
context); each worker loads the shader and builds its programs itself on
its first task.  Workers ignore SIGINT: a Ctrl-C reaches the parent, which
sets a shared stop event; every running restart stops after its current
iteration and returns its best so far, restarts not yet started are
cancelled, and the caller gets the finished results with
``interrupted=True``.  A time budget (``FitConfig.time_budget``, counted
from the end of each process's kernel builds) is checked by each restart:
a restart that starts after it only evaluates its starting point, so every
restart has a result.  Without ``iters`` (``FitConfig.iters`` None: the
iterations follow the budget) the restarts share it: each process runs
its restarts one after the other, in index order, and restart k runs until
the time its process has left, spread evenly over the
``ceil((N - k) / jobs)`` rounds of restarts still to come there
(``adelta.fit.schedule.budget_share``), or until it converges; so time a restart
leaves unused goes to the later ones.  Workers send throttled progress messages (at most
about four a second each, plus the first and last) through a queue.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue as _queue
import signal
import time as _time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import replace

import numpy as np

from adelta.fit.optimize import Control, FitConfig, Problem, RestartResult, optimise_restart
from adelta.fit.progress import iteration as iteration_event

REPORT_INTERVAL_S = 0.25


RESTART_SPREAD = 0.15  # default: restarts draw within 15% of each range around the start


def initial_vectors(layout, base: np.ndarray, restarts: int, seed: int, frozen=(),
                    spread: float | None = RESTART_SPREAD) -> list[np.ndarray]:
    """The starting vector of each restart (see the module docstring):
    restart 0 is ``base``; later ones draw each free component from its
    ``init in`` interval when the file gives one, else (bounded
    components) uniformly within ``spread`` x its range width of ``base``
    (a size, a range inside (0, inf): uniformly in its logarithm, within
    ``spread`` x ``log(hi / lo)``), inside the range, or from the whole
    range when ``spread`` is None."""
    base = np.asarray(base, dtype=np.float64)
    lo, hi = layout.lo_hi()
    ilo, ihi = layout.init_lo_hi()
    free = np.ones(layout.size, dtype=bool)
    free[list(frozen)] = False
    steered = free & np.isfinite(ilo) & np.isfinite(ihi)
    bounded = free & ~steered & np.isfinite(lo) & np.isfinite(hi)
    dlo, dhi = ilo.copy(), ihi.copy()  # the interval each component is drawn from
    if spread is None:
        dlo[bounded], dhi[bounded] = lo[bounded], hi[bounded]
    else:
        half = float(spread) * (hi[bounded] - lo[bounded])
        centre = np.clip(base[bounded], lo[bounded], hi[bounded])
        dlo[bounded] = np.maximum(lo[bounded], centre - half)
        dhi[bounded] = np.minimum(hi[bounded], centre + half)
    # a size (a range inside (0, inf)) is drawn within a factor: uniformly in its logarithm
    scale = bounded & (lo > 0) if spread is not None else np.zeros(layout.size, dtype=bool)
    if scale.any():
        half = float(spread) * np.log(hi[scale] / lo[scale])
        centre = np.log(np.clip(base[scale], lo[scale], hi[scale]))
        dlo[scale] = np.maximum(np.log(lo[scale]), centre - half)
        dhi[scale] = np.minimum(np.log(hi[scale]), centre + half)
    mask = steered | bounded
    out = [base.copy()]
    for k in range(1, restarts):
        u = np.random.default_rng([int(seed), k, 0x494E4954]).random(layout.size)
        v = base.copy()
        v[mask] = dlo[mask] + u[mask] * (dhi[mask] - dlo[mask])
        v[scale] = np.clip(np.exp(v[scale]), lo[scale], hi[scale])
        out.append(v)
    return out


def available_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


# ------------------------------------------------------------------ in-process

class _LocalControl(Control):
    def __init__(self, on_progress):
        self.on_progress = on_progress
        self.stop = False

    def should_stop(self) -> bool:
        return self.stop

    def report(self, restart, iteration, seconds, loss, best, done=False):
        if self.on_progress is not None:
            self.on_progress(iteration_event(restart, iteration, seconds, loss, best, done))


def _run_local(config, target, inits, on_progress, shader):
    control = _LocalControl(on_progress)
    results: list[RestartResult] = []
    interrupted = False
    try:
        problem = Problem(config, target, shader)
        for k, x0 in enumerate(inits):
            result = optimise_restart(problem, k, x0, control)
            results.append(result)
            if result.stopped == "interrupted":
                interrupted = True
                break
    except KeyboardInterrupt:
        interrupted = True
    return results, interrupted


# ------------------------------------------------------------------ process pool

_WORKER: dict = {}  # this worker process's state, set by _init_worker


class _WorkerControl(Control):
    def __init__(self, stop, messages):
        self.stop = stop
        self.messages = messages
        self.last = 0.0

    def should_stop(self) -> bool:
        return self.stop.is_set()

    def report(self, restart, iteration, seconds, loss, best, done=False):
        now = _time.monotonic()
        if done or iteration == 0 or now - self.last >= REPORT_INTERVAL_S:
            self.last = now
            try:
                self.messages.put_nowait(iteration_event(restart, iteration, seconds, loss, best, done))
            except (_queue.Full, OSError, ValueError):
                pass


def _init_worker(config, target, stop, messages):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER.clear()
    _WORKER.update(config=config, target=target, control=_WorkerControl(stop, messages), problem=None)


def _run_one(restart: int, x0: np.ndarray) -> RestartResult:
    if _WORKER["problem"] is None:
        _WORKER["problem"] = Problem(_WORKER["config"], _WORKER["target"])
    return optimise_restart(_WORKER["problem"], restart, x0, _WORKER["control"])


def _drain(messages, on_progress, timeout: float) -> None:
    try:
        msg = messages.get(timeout=timeout)
    except _queue.Empty:
        return
    while True:
        if on_progress is not None:
            on_progress(msg)
        try:
            msg = messages.get_nowait()
        except _queue.Empty:
            return


def _run_pool(config, target, inits, jobs, on_progress):
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    messages = ctx.Queue()
    interrupted = False
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                             initargs=(config, target, stop, messages)) as pool:
        futures = [pool.submit(_run_one, k, x0) for k, x0 in enumerate(inits)]
        try:
            while not all(f.done() for f in futures):
                _drain(messages, on_progress, 0.1)
        except KeyboardInterrupt:
            interrupted = True
            stop.set()
            for f in futures:
                f.cancel()
            try:
                while not all(f.done() for f in futures):
                    _drain(messages, None, 0.1)
            except KeyboardInterrupt:  # a second Ctrl-C: stop waiting
                for p in list(getattr(pool, "_processes", {}).values()):
                    p.terminate()
        try:
            _drain(messages, on_progress if not interrupted else None, 0.0)
        except KeyboardInterrupt:
            interrupted = True
        results = []
        for f in futures:
            if f.cancelled() or not f.done():
                continue
            try:
                results.append(f.result())
            except BrokenProcessPool:
                interrupted = True
    messages.close()
    return results, interrupted


# ------------------------------------------------------------------ entry point

def run_restarts(config: FitConfig, target: np.ndarray, inits: list[np.ndarray], jobs: int | None = None,
                 on_progress=None, shader=None) -> tuple[list[RestartResult], bool]:
    """Run every restart; returns (results sorted by restart index,
    interrupted).  ``target`` is HxWx3, top row first.  ``on_progress``
    is called in this process with ``iteration`` events
    (``adelta.fit.progress``) (every iteration
    in-process, throttled from workers); raising KeyboardInterrupt from it
    stops the fit like Ctrl-C.  ``shader`` (in-process only) reuses an
    already loaded shader."""
    n = len(inits)
    jobs = min(n, available_cores()) if jobs is None else max(1, min(int(jobs), n))
    config = replace(config, restarts=n, jobs=jobs)   # how a budget-following fit shares its time
    if jobs <= 1:
        results, interrupted = _run_local(config, target, inits, on_progress, shader)
    else:
        results, interrupted = _run_pool(config, target, inits, jobs, on_progress)
    results.sort(key=lambda r: r.restart)
    return results, interrupted


def best_result(results: list[RestartResult]) -> RestartResult | None:
    """The restart with the lowest finite loss (the lowest index on a tie)."""
    finite = [r for r in results if math.isfinite(r.loss)]
    if not finite:
        return None
    return min(finite, key=lambda r: (r.loss, r.restart))
