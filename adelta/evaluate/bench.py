"""The paper's restart benchmark (section 8.2, Table 4, Figure 8): ``adelta bench``.

    adelta bench corpus/olympic_rings.adsl targets/olympic_rings.png --size 240x120 \\
        --restarts 4 --iters 300 --variants ours,ours_norv,fd,spsa -o out/bench

Every variant runs the same restarts (the same starting points).  By
default every restart starts from a point drawn uniformly from the
parameters' ranges, the paper's protocol (``adelta.fit.restarts.initial_vectors``
restarts 1..N with ``spread=None``, not ``adelta fit``'s draws near the
file's values; a parameter declared with ``init in [LO, HI]`` draws from
that interval instead; unbounded components keep the file's values); ``--include-init``
makes the first restart start from the file's values (``adelta fit``'s
restart 0), which for a corpus file tuned to its target is no test at all.

Variants (``--variants``, comma separated):

``ours``        adelta with random variables (the paper's default)
``ours_norv``   adelta without random variables (O/wo)
``fd``          finite differences with random variables, one variant per
                ``--fd-steps`` step (``fd@1e-3``)
``fd_norv``     the same without random variables
``spsa``        SPSA (one perturbation per iteration) with random variables,
                one variant per step (``--spsa-iters`` iterations)
``spsa_norv``   the same without random variables
``ad``          plain AD (not in the paper's table)

A single step may be named directly (``fd@1e-2``).  FD* (SPSA*) is the FD
(SPSA) variant, over steps and random-variable choices, with the lowest
final loss over all its restarts (the paper's choice).

Success: a restart succeeds when the running minimum of its full-resolution
L2 (no noise, logged every iteration by ``adelta.fit.optimize``) falls below
``2 x L_min``, L_min the lowest loss of any restart of any variant; its
success time is the first logged time at which it does.  Median success
time: over the restarts that succeed.  Expected time to success: restarts
are drawn with replacement (fixed seed), their full runtimes summed until
one that succeeds is drawn, whose success time is added; averaged over
``--resamples`` trials (``inf`` when none succeeds).

Restarts run on a local process pool (``--jobs``, default one per core) or,
with ``--dask ADDRESS``, on an existing Dask cluster
(``distributed.Client(ADDRESS)``; install ``dask[distributed]``).  A
scheduler that does not answer within ``DASK_CONNECT_TIMEOUT_S`` (5 s), or
a malformed address, is an error naming the address (exit status 2).

Nothing is printed: progress goes to a callback as ``adelta fit``'s does
(``adelta.fit.progress``; ``adelta bench`` shows it as ``adelta fit``
does, counting every variant's restarts), and a bad option is an
``OptionError`` naming the Python parameter (``variants``; the command
shows ``--variants``).

Ctrl-C (or SIGTERM for the command) stops the benchmark: pool workers are
told to stop, get ``INTERRUPT_GRACE_S`` (2 s) to return and are then
terminated (Dask tasks are cancelled); the restarts that had finished
are summarised and written as usual, the tables and the plot marked
partial (``table.json``: ``partial``, ``finished_restarts``,
``planned_restarts``), and the command exits 130.  A restart the interrupt cut short is left out.  Outputs are
written atomically.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import time as _time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from adelta.diagnostics import OptionError
from adelta.fit.progress import DONE, NOTE, START, Progress, reporter
from adelta.io.atomic import atomic_path, atomic_write_text
from adelta.params import checked, count, parse_rv_scale, positive_numbers, seed_value

PAPER_STEPS = (1e-1, 1e-2, 1e-3, 1e-4, 1e-5)
FAMILIES = ("ours", "ours_norv", "fd", "fd_norv", "spsa", "spsa_norv", "ad")
DEFAULT_VARIANTS = "ours,ours_norv,fd,fd_norv,spsa,spsa_norv"


@dataclass(frozen=True)
class Variant:
    name: str
    method: str
    random_vars: bool
    step: float | None = None
    family: str = ""   # ours | ours_norv | fd | spsa | ad

    @property
    def column(self) -> str:
        return {"ours": "Ours", "ours_norv": "O/wo", "fd": "FD*", "spsa": "SPSA*", "ad": "AD"}[self.family]


def parse_variants(text: str, fd_steps, spsa_steps) -> list[Variant]:
    out: list[Variant] = []
    for raw in str(text).split(","):
        name = raw.strip()
        if not name:
            continue
        base, _, step_text = name.partition("@")
        if base not in FAMILIES:
            raise OptionError("variants", f": unknown variant '{name}' (choose {', '.join(FAMILIES)}, "
                              "optionally with @STEP for fd/spsa)")
        norv = base.endswith("_norv")
        method = {"ours": "adelta", "ours_norv": "adelta", "ad": "ad"}.get(base, base.split("_")[0])
        if method in ("fd", "spsa"):
            if step_text:
                try:
                    steps = [float(step_text)]
                except ValueError:
                    raise OptionError("variants", f": bad step in '{name}'") from None
            else:
                steps = list(fd_steps if method == "fd" else spsa_steps)
            for s in steps:
                out.append(Variant(f"{base}@{s:g}", method, not norv, s, method))
        else:
            if step_text:
                raise OptionError("variants", f": '{base}' takes no step")
            out.append(Variant(base, method, not norv and base != "ad", None, base))
    if not out:
        raise OptionError("variants", ": no variant given")
    names = [v.name for v in out]
    if len(set(names)) != len(names):
        raise OptionError("variants", ": a variant is named twice")
    return out


# ------------------------------------------------------------------ metrics

def running_min(losses) -> np.ndarray:
    return np.minimum.accumulate(np.asarray(losses, dtype=np.float64))


def success_time(seconds, losses, threshold: float) -> float | None:
    """The first logged time at which the running minimum is below
    ``threshold`` (None: never)."""
    rm = running_min(losses)
    hit = np.nonzero(rm < threshold)[0]
    return float(np.asarray(seconds, dtype=np.float64)[hit[0]]) if hit.size else None


def median_success_time(success_times) -> float:
    ok = [t for t in success_times if t is not None]
    return float(np.median(ok)) if ok else math.inf


def expected_time_to_success(success_times, runtimes, trials: int = 10000, seed: int = 0,
                             max_draws: int = 100000) -> float:
    """Draw restarts with replacement, summing the full runtimes of failed
    ones until a successful one is drawn (its success time added); the mean
    over ``trials``.  ``inf`` when no restart succeeds."""
    n = len(success_times)
    if n == 0 or all(t is None for t in success_times):
        return math.inf
    ok = np.array([t is not None for t in success_times])
    st = np.array([t if t is not None else 0.0 for t in success_times], dtype=np.float64)
    rt = np.asarray(runtimes, dtype=np.float64)
    rng = np.random.default_rng(seed)
    total = 0.0
    for _ in range(trials):
        acc = 0.0
        for _ in range(max_draws):
            k = int(rng.integers(n))
            if ok[k]:
                acc += st[k]
                break
            acc += rt[k]
        total += acc
    return total / trials


def expected_time_closed_form(success_times, runtimes) -> float:
    """The limit of ``expected_time_to_success`` for infinitely many trials:
    (failures' mean runtime x (1-p)/p) + mean success time, p the success
    fraction."""
    ok = [t for t in success_times if t is not None]
    if not ok:
        return math.inf
    fail = [r for t, r in zip(success_times, runtimes) if t is None]
    p = len(ok) / len(success_times)
    mean_fail = float(np.mean(fail)) if fail else 0.0
    return mean_fail * (1 - p) / p + float(np.mean(ok))


# ------------------------------------------------------------------ running restarts

_PROBLEMS: dict = {}
DASK_CONNECT_TIMEOUT_S = 5.0   # how long to try to reach a --dask scheduler
INTERRUPT_GRACE_S = 2.0        # how long interrupted workers get to return before they are terminated


def run_task(config, target, restart: int, x0, time_budget: float | None, control=None):
    """One restart of one variant (in this process, a pool worker or a Dask
    worker); ``control`` (an ``adelta.fit.optimize.Control``) may stop it
    and receives its progress."""
    from adelta.fit.optimize import Control, Problem, optimise_restart
    key = (config.shader_path, config.size, config.method, config.random_vars, config.step,
           config.iters, config.backend, config.fp64, config.seed, config.loss)
    problem = _PROBLEMS.get(key)
    if problem is None:
        problem = _PROBLEMS[key] = Problem(config, target)
        # Warm-up: one iteration compiles the kernels, so that compilation
        # is not counted in the first restart's times.
        problem.config = replace(config, iters=1, deadline=None)
        if optimise_restart(problem, restart, x0, Control()).stopped == "interrupted":
            del _PROBLEMS[key]
            raise KeyboardInterrupt  # a Ctrl-C caught by the warm-up restart
    deadline = None if time_budget is None else _time.monotonic() + float(time_budget)
    problem.config = replace(config, deadline=deadline)
    r = optimise_restart(problem, restart, x0, control or Control())
    return {"restart": r.restart, "loss": float(r.loss), "init_loss": float(r.init_loss),
            "iterations": int(r.iterations), "seconds": float(r.seconds), "stopped": r.stopped,
            "log_seconds": np.asarray(r.log_seconds, dtype=np.float64).tolist(),
            "log_loss": np.asarray(r.log_loss, dtype=np.float64).tolist(),
            "log_iteration": np.asarray(r.log_iteration).astype(int).tolist(),
            "theta": np.asarray(r.theta, dtype=np.float64).tolist(), "error": r.error}


def _task_control(index: int, sink):
    """A Control that reports as task ``index`` to ``sink`` (in this process)."""
    from adelta.fit.optimize import Control
    from adelta.fit.progress import iteration as event

    class TaskControl(Control):
        def report(self, restart, iteration, seconds, loss, best, done=False):
            if sink is not None:
                sink(event(index, iteration, seconds, loss, best, done))
    return TaskControl()


_WORKER: dict = {}  # a pool worker's control, set by _init_worker


def _init_worker(stop, messages):
    """Pool workers ignore SIGINT (the parent stops them through ``stop``)
    and send throttled progress through ``messages``
    (``adelta.fit.restarts``' worker control, reporting the task index)."""
    import signal
    from adelta.fit.restarts import _WorkerControl

    class TaskWorkerControl(_WorkerControl):
        index = 0

        def report(self, restart, *args, **kw):
            super().report(self.index, *args, **kw)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _WORKER["control"] = TaskWorkerControl(stop, messages)


def _pool_task(index: int, *args):
    control = _WORKER["control"]
    control.index = index
    return run_task(*args, control=control)


def _run_local(tasks, on_progress):
    """Every task in this process, in order; Ctrl-C ends the one running
    (``optimise_restart`` returns it as interrupted) and the rest."""
    results = {}
    for index, (key, args) in enumerate(tasks):
        try:
            r = run_task(*args, control=_task_control(index, on_progress))
        except KeyboardInterrupt:  # building the programs or the kernels
            return results, True
        if r["stopped"] == "interrupted":
            return results, True
        results[key] = r
    return results, False


def _run_pool(tasks, jobs: int, on_progress):
    """The tasks on a local process pool (spawn).  On Ctrl-C the workers are
    told to stop, get INTERRUPT_GRACE_S to return, and are terminated
    (one still building its kernels would take minutes)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    from adelta.fit.restarts import _drain
    ctx = mp.get_context("spawn")
    stop, messages = ctx.Event(), ctx.Queue()
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker,
                               initargs=(stop, messages))
    interrupted = False
    futures = {}
    try:
        try:
            for index, (key, args) in enumerate(tasks):
                futures[pool.submit(_pool_task, index, *args)] = key
            while not all(f.done() for f in futures):
                _drain(messages, on_progress, 0.1)
            _drain(messages, on_progress, 0.0)
        except KeyboardInterrupt:
            interrupted = True
            stop.set()
            for f in futures:
                f.cancel()
            deadline = _time.monotonic() + INTERRUPT_GRACE_S
            try:
                while not all(f.done() for f in futures) and _time.monotonic() < deadline:
                    _drain(messages, None, 0.1)
            except KeyboardInterrupt:  # a second Ctrl-C: stop waiting
                pass
        results = {}
        for f, key in futures.items():
            if interrupted and not (f.done() and not f.cancelled() and f.exception() is None):
                continue  # cancelled, or its worker terminated
            r = f.result()  # a worker's error is raised here
            if r["stopped"] != "interrupted":
                results[key] = r
        return results, interrupted
    finally:
        processes = list((getattr(pool, "_processes", None) or {}).values())
        if interrupted:
            for p in processes:
                p.terminate()
        pool.shutdown(wait=not interrupted, cancel_futures=True)
        for p in processes:
            p.join(timeout=INTERRUPT_GRACE_S)
        messages.close()
        messages.cancel_join_thread()


def _run_dask(tasks, address: str, on_progress):
    """The tasks on the Dask scheduler at ``address``; progress as each
    finishes.  An unreachable scheduler is an AdeltaError naming it."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise OptionError("dask", " needs the 'distributed' package: pip install 'dask[distributed]'") from None
    from adelta.fit.progress import iteration
    try:
        client = Client(address, timeout=DASK_CONNECT_TIMEOUT_S)
    except (OSError, ValueError, TypeError) as exc:  # refused / timed out (OSError), a malformed address
        raise OptionError("dask", f": cannot reach the Dask scheduler at '{address}': {exc}") from None
    results, interrupted = {}, False
    with client:
        futures = {client.submit(run_task, *args, pure=False): (index, key)
                   for index, (key, args) in enumerate(tasks)}
        try:
            for f in as_completed(list(futures)):
                index, key = futures[f]
                r = f.result()
                results[key] = r
                if on_progress is not None:
                    on_progress(iteration(index, r["iterations"], r["seconds"], r["loss"], r["loss"], True))
        except KeyboardInterrupt:
            interrupted = True
            client.cancel([f for f in futures if not f.done()])
    return results, interrupted


def _submit_all(tasks, jobs: int | None, dask: str | None, on_progress=None):
    """tasks: list of (key, args); returns ({key: result} of the finished
    ones, interrupted).  ``on_progress`` gets ``iteration`` events
    (``adelta.fit.progress``) whose ``restart`` is the task's index."""
    if dask:
        return _run_dask(tasks, dask, on_progress)
    from adelta.fit.restarts import available_cores
    jobs = min(len(tasks), available_cores()) if jobs is None else max(1, int(jobs))
    if jobs <= 1:
        return _run_local(tasks, on_progress)
    return _run_pool(tasks, jobs, on_progress)


# ------------------------------------------------------------------ the benchmark

@dataclass
class BenchResult:
    table: dict
    outdir: str | None = None
    runs: dict = field(default_factory=dict)
    interrupted: bool = False   # Ctrl-C / SIGTERM: the table has the restarts that finished before it


def bench(shader_path, target_path, outdir=None, *, size=None, restarts: int = 4, iters: int = 300,
          variants: str = DEFAULT_VARIANTS, fd_steps=PAPER_STEPS, spsa_steps=PAPER_STEPS,
          spsa_iters: int | None = None, time_budget: float | None = None, backend: str | None = None,
          seed: int = 0, jobs: int | None = None, dask: str | None = None, include_init: bool = False,
          resamples: int = 10000, loss: str = "multiscale", fp64: bool = False, progress=None,
          rv_scale=None, resample: bool = False, while_writing=None) -> BenchResult:
    """Run the benchmark (the module docstring) and write OUTDIR (``None``:
    nothing).  A KeyboardInterrupt (Ctrl-C) while the restarts run ends
    them: the result holds the finished ones, ``interrupted`` set.  A bad
    option is an ``OptionError`` naming the parameter (``restarts``).
    Nothing is printed: ``progress(event)`` gets the events of
    ``adelta.fit.progress`` (each iteration event's ``restart`` is the
    index of a variant x restart task); ``while_writing`` is a context
    manager the tables are made and written in, as ``fit`` takes it."""
    from adelta.api import Shader
    from adelta.runtime.backend import default_backend
    from adelta.fit.command import _parse_size
    from adelta.fit.optimize import FitConfig
    from adelta.fit.restarts import initial_vectors
    from adelta.io.images import read_image
    report = reporter(progress)
    restarts, iters = checked(count, "restarts", restarts), checked(count, "iters", iters)
    if spsa_iters is not None:
        spsa_iters = checked(count, "spsa_iters", spsa_iters)
    seed, resamples = checked(seed_value, "seed", seed), checked(count, "resamples", resamples)
    if jobs is not None:
        jobs = checked(count, "jobs", jobs)
    fd_steps = checked(positive_numbers, "fd_steps", fd_steps)
    spsa_steps = checked(positive_numbers, "spsa_steps", spsa_steps)
    t_start = _time.monotonic()
    size = _parse_size(size)
    backend = backend or default_backend()
    vlist = parse_variants(variants, fd_steps, spsa_steps)
    shader_path = str(shader_path)
    shader = Shader.load(shader_path)
    rv_default, rv_overrides = checked(lambda _, v: parse_rv_scale(v), "rv_scale", rv_scale)
    shader.default_scales(1.0, rv_overrides)  # unknown names fail here
    target = read_image(str(target_path), size=size, resample=resample,
                        report=lambda line: report(Progress(NOTE, message=line)))
    size = (target.shape[1], target.shape[0])
    base = shader.layout.init_vector()
    # the paper's protocol: restarts drawn from the whole ranges (or the `init in` intervals)
    inits = initial_vectors(shader.layout, base, restarts + (0 if include_init else 1), seed, spread=None)
    if not include_init:
        inits = inits[1:]
    tasks, task_iters = [], []
    for v in vlist:
        it = (spsa_iters or iters) if v.method == "spsa" else iters
        task_iters += [it] * len(inits)
        cfg = FitConfig(shader_path=shader_path, size=size, iters=it, method=v.method,
                        random_vars=v.random_vars, step=v.step, backend=backend, seed=seed,
                        loss=loss, fp64=fp64, rv_scale=rv_default, rv_overrides=rv_overrides)
        for k, x0 in enumerate(inits):
            tasks.append(((v.name, k), (cfg, target, k + (0 if include_init else 1), x0, time_budget)))
    report(Progress(START, plan=tuple(task_iters),
                    message=f"{len(vlist)} variant(s) x {len(inits)} restart(s) at {size[0]}x{size[1]}, "
                            f"{'dask ' + dask if dask else 'local pool'}"))
    results, interrupted = _submit_all(tasks, jobs, dask, report)
    with while_writing or contextlib.nullcontext(()) as got:  # a Ctrl-C may wait for the tables
        runs = {v.name: [results[(v.name, k)] for k in range(len(inits)) if (v.name, k) in results]
                for v in vlist}
        table = summarise(runs, vlist, resamples=resamples, seed=seed)
        table.update({"shader": shader_path, "target": str(target_path), "size": list(size),
                      "partial": interrupted, "finished_restarts": len(results), "planned_restarts": len(tasks),
                      "restarts": len(inits), "iters": iters, "spsa_iters": spsa_iters or iters,
                      "time_budget": time_budget, "backend": backend, "include_init": include_init,
                      "rv_scale": rv_scale if rv_scale is None or isinstance(rv_scale, (int, float))
                      else str(rv_scale),
                      "wall_seconds": _time.monotonic() - t_start, "seed": seed, "loss": loss,
                      "cpu_cores": os.cpu_count()})
        if outdir is not None:
            write_outputs(Path(outdir), table, runs, vlist)
    interrupted = interrupted or bool(got)
    where = f"; wrote {outdir} (partial)" if outdir is not None else ""
    report(Progress(DONE, message=f"interrupted after {len(results)} of {len(tasks)} restarts{where}"
                    if interrupted else ""))
    return BenchResult(table, str(outdir) if outdir is not None else None, runs, interrupted)


def summarise(runs: dict, vlist: list[Variant], resamples: int = 10000, seed: int = 0) -> dict:
    lmin = min((min(r["log_loss"]) for rs in runs.values() for r in rs if r["log_loss"]), default=math.inf)
    threshold = 2.0 * lmin
    per = {}
    for v in vlist:
        rs = runs[v.name]  # none where an interrupt came before any of the variant's restarts finished
        st = [success_time(r["log_seconds"], r["log_loss"], threshold) for r in rs]
        rt = [r["log_seconds"][-1] if r["log_seconds"] else r["seconds"] for r in rs]

        def median(values):
            return float(np.median(values)) if len(values) else math.inf
        per[v.name] = {"family": v.family, "method": v.method, "random_vars": v.random_vars, "step": v.step,
                       "best_loss": min((r["loss"] for r in rs), default=math.inf),
                       "median_final_loss": median([r["loss"] for r in rs]),
                       "successes": sum(t is not None for t in st), "restarts": len(rs),
                       "success_times": st, "runtimes": rt,
                       "median_runtime": median(rt),
                       "median_iterations": median([r["iterations"] for r in rs]),
                       "median_success_time": median_success_time(st),
                       "expected_time_to_success": expected_time_to_success(st, rt, resamples, seed)}
    columns = {}
    for fam in ("ours", "ours_norv", "fd", "spsa", "ad"):
        members = [v for v in vlist if v.family == fam]
        if not members:
            continue
        best = min(members, key=lambda v: (per[v.name]["best_loss"], v.name))
        columns[members[0].column] = {"variant": best.name,
                                      "median_success_time": per[best.name]["median_success_time"],
                                      "expected_time_to_success": per[best.name]["expected_time_to_success"],
                                      "successes": per[best.name]["successes"],
                                      "best_loss": per[best.name]["best_loss"]}
    return {"L_min": lmin, "threshold": threshold, "variants": per, "columns": columns,
            "resamples": resamples}


def _fmt(t) -> str:
    return "×" if t is None or not math.isfinite(t) else f"{t:.2f}"


def table_markdown(table: dict) -> str:
    w, h = table.get("size", ["?", "?"])
    cols = list(table["columns"])
    partial = (f" (partial: interrupted after {table.get('finished_restarts')} of "
               f"{table.get('planned_restarts')} restarts)") if table.get("partial") else ""
    lines = [f"# adelta bench: {Path(str(table.get('shader', ''))).name}{partial}", "",
             f"Scale: {w}x{h}, {table.get('restarts')} restarts per variant, {table.get('iters')} iterations per "
             f"restart (SPSA {table.get('spsa_iters')}), time budget per restart "
             f"{table.get('time_budget') or 'none'}, backend {table.get('backend')}, "
             f"random-variable scale {table.get('rv_scale') or 'automatic (adelta.sampling)'}, "
             f"{table.get('cpu_cores')} CPU cores; seconds of wall time per restart. "
             + ("Partial: the restarts that finished before the interrupt only (a restart it cut short is "
                "left out). " if table.get("partial") else "") +
             f"L_min = {table['L_min']:.4g}, success = running min L2 < {table['threshold']:.4g} (2 x L_min). "
             f"Expected time: {table.get('resamples')} resampling trials. × = never succeeded.", "",
             "| Shader | " + " | ".join(f"Med. {c}" for c in cols) + " | "
             + " | ".join(f"Exp. {c}" for c in cols) + " |",
             "|---" * (1 + 2 * len(cols)) + "|",
             f"| {Path(str(table.get('shader', ''))).stem} | "
             + " | ".join(_fmt(table["columns"][c]["median_success_time"]) for c in cols) + " | "
             + " | ".join(_fmt(table["columns"][c]["expected_time_to_success"]) for c in cols) + " |", "",
             "Starred columns pick, per family, the variant with the lowest loss over all its restarts: "
             + ", ".join(f"{c} = `{table['columns'][c]['variant']}`" for c in cols) + ".", "",
             "| variant | successes | best L2 | median final L2 | median runtime s | median iters | "
             "median success s | expected s |", "|---|---|---|---|---|---|---|---|"]
    for name, p in table["variants"].items():
        lines.append(f"| `{name}` | {p['successes']}/{p['restarts']} | {p['best_loss']:.4g} | "
                     f"{p['median_final_loss']:.4g} | {p['median_runtime']:.2f} | {p['median_iterations']:.0f} | "
                     f"{_fmt(p['median_success_time'])} | {_fmt(p['expected_time_to_success'])} |")
    return "\n".join(lines) + "\n"


def _jsonable(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    return obj


def convergence_plot(path: Path, table: dict, runs: dict, vlist: list[Variant]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    lmin = table["L_min"]
    shown = {table["columns"][c]["variant"]: c for c in table["columns"]}
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (name, label) in enumerate(shown.items()):
        rs = runs[name]
        if not rs:  # interrupted before any of its restarts finished
            continue
        colour = colours[j % len(colours)]
        tmax = max((r["log_seconds"][-1] for r in rs if r["log_seconds"]), default=1.0)
        grid = np.linspace(0.0, tmax, 400)
        curves = []
        for r in rs:
            s = np.asarray(r["log_seconds"])
            rm = running_min(r["log_loss"])
            idx = np.searchsorted(s, grid, side="right") - 1
            c = np.where(idx >= 0, rm[np.clip(idx, 0, None)], rm[0])
            curves.append(np.log10(np.maximum(c, 1e-30) / lmin))
            ax.plot(grid, curves[-1], color=colour, alpha=0.15, lw=0.8)
        ax.plot(grid, np.median(curves, axis=0), color=colour, lw=2.2, label=f"{label} ({name})")
        mst = table["variants"][name]["median_success_time"]
        if math.isfinite(mst):
            ax.plot([mst], [math.log10(2.0)], "o", color=colour, ms=7)
    ax.axhline(math.log10(2.0), color="grey", lw=1.5)
    ax.set_xscale("symlog", linthresh=0.1)
    ax.set_xlim(left=0.0)
    ax.set_xlabel("seconds (wall time per restart)")
    ax.set_ylabel("log10(L2 / L_min)")
    w, h = table.get("size", ["?", "?"])
    partial = (f" (partial: {table.get('finished_restarts')} of {table.get('planned_restarts')} restarts)"
               if table.get("partial") else "")
    ax.set_title(f"{Path(str(table.get('shader', ''))).stem} {w}x{h}: median of {table.get('restarts')} "
                 f"restarts{partial}")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def write_outputs(out: Path, table: dict, runs: dict, vlist: list[Variant]) -> None:
    """table.md, table.json and convergence.png in ``out``, each written
    atomically (``adelta.io.atomic``)."""
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "table.md", table_markdown(table))
    atomic_write_text(out / "table.json", json.dumps(_jsonable(dict(table, runs=runs)), indent=1))
    convergence_plot(out / "convergence.png", table, runs, vlist)
