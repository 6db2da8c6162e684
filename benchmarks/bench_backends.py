"""OpenCL backend against llvmpipe, numpy and (with --peers) JAX and Dr.Jit.

For every ``corpus/*.adsl`` and the held-out ``benchmarks/heldout/flower.adsl``
at 512x512, in ONE run, interleaved: every round times each case of every
shader once (round-robin, so that load from elsewhere on the shared machine
hits all cases alike; in a fresh seeded random order each round, with
``--gap-ms`` idle before each case, so that no case always follows the same
one), and a case's figure is the median and the minimum over ``--frames``
rounds, after one warm-up call each (kernel builds, GL compile, jit).  The
GL context is held current through the rounds, as a GL application holds
it.  Cases, all with readback into numpy:

* ``cl`` / ``np`` / ``gl``  ``shader.frames(size, backend=B).render`` for
              opencl, numpy and gl (Mesa llvmpipe rendering the pasteable
              Shadertoy GLSL export, float RGB readback): HxWx3, top row
              first; the call ``adelta render --repeat --timings`` times
              (``render_cases``)
* ``gl_min``  an independent minimal moderngl loop of the same export
              (``minimal_gl_loop``): the GL figure must not exceed it
* ``grad``    the Aδ gradient of all parameter components on OpenCL in the
              fitting form: one program with every ``Wrt(Op.PARAM, i)``,
              seeds of ones, ``evaluate(..., reduce=True)`` (sums only)
* ``grad_block``  the same gradient with the one-kernel lazy blocks
              (``OpenCLRuntime(lazy="block")``), the split's predecessor
* ``gmap``    ``shader.grad(size, comp, backend="opencl")``: the per-pixel
              map of one component (the first geometric one)
* ``cl_eval`` / ``cl_sums``  diagnostics: ``get_backend("opencl").evaluate``
              of the forward program returning the three planes (bottom row
              first, no stacking or flipping) and with ``reduce=True``
* with ``--peers``: ``jax_fwd jax_grad drjit_fwd drjit_grad``, the
  transcriptions in ``benchmarks/peers/`` (forward image HxWx3 read back;
  d sum(R+G+B) / d all parameters), each peer in its own worker process
  driven in the same round-robin (times measured in the worker around the
  call alone).

Then the command's own path: ``adelta render FILE --backend B --repeat
--command-frames --timings T`` in a process per shader and backend
(``--command-rounds`` rounds), so that the report gives each ratio both ways,
from the rounds and from the command.

Then the kernel build time, cold (a subprocess with ``POCL_CACHE_DIR`` in a
fresh temporary directory) and cached (a second subprocess on that
directory): first render and first gradient call per shader.

    .venv/bin/python benchmarks/bench_backends.py [--frames 30] [--peers] [--json OUT] [--only star flower]

Prints markdown tables: per-frame times, the issue's ratios (OpenCL vs
llvmpipe >= 2x, vs numpy >= 5x, gradient <= 3x render), megapixels per
second, the peers and the build times, with the date and the CPU model.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import functools
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from adelta.api import Shader, get_backend, parse_size  # noqa: E402
from adelta.runtime.backend import EvalInputs  # noqa: E402
from adelta.ir.ops import Op  # noqa: E402
from adelta.transform.gradient import Wrt  # noqa: E402

PEER_WORKER = ROOT / "benchmarks" / "peers" / "worker.py"
PEERS = ("jax", "drjit")
LLVM19_CANDIDATES = ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so",
                     "/usr/lib/llvm-19/lib/libLLVM.so.19.1", "/usr/lib/llvm-19/lib/libLLVM-19.so")
PROBE_MARK = "BUILD_PROBE_JSON "
# written for the speed check, not tuned on: star.adsl's kind of work, none of its code
HELD_OUT = ("benchmarks/heldout/flower.adsl",)
OURS = ("cl", "np", "gl", "gl_min", "grad", "gmap", "cl_eval", "cl_sums")


# ---------------------------------------------------------------- machine

def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name:"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown CPU"


def loadavg() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def drjit_llvm_path() -> str | None:
    if os.environ.get("DRJIT_LIBLLVM_PATH"):
        return os.environ["DRJIT_LIBLLVM_PATH"]
    for path in LLVM19_CANDIDATES:
        if os.path.exists(path):
            return path
    return None


# ---------------------------------------------------------------- shaders

class Case:
    """One timed thing: ``fn()`` runs it and returns its time in ms (or
    raises); ``times`` collects the rounds."""

    def __init__(self, shader: str, key: str, fn):
        self.shader, self.key, self.fn = shader, key, fn
        self.times: list[float] = []
        self.first_ms: float | None = None
        self.error: str | None = None

    def run(self) -> float:
        return self.fn()

    def stats(self):
        if not self.times:
            return None
        return statistics.median(self.times), min(self.times)


def _timed(fn):
    def run():
        t0 = time.perf_counter()
        fn()
        return (time.perf_counter() - t0) * 1e3
    return run


def first_geometric(shader: Shader) -> str:
    names = [n for p in shader.params for n in p.component_names()]
    dirac = shader.dirac_components
    return names[dirac[0] if dirac else 0]


@functools.lru_cache(maxsize=None)
def block_runtime():
    from adelta.runtime.opencl import OpenCLRuntime
    return OpenCLRuntime(lazy="block")


def render_cases(shader: Shader, size) -> dict:
    """The render cases, each ``Shader.frames(...).render``: the very call
    ``adelta render --repeat --timings`` times (tests/test_render_frames.py
    checks that they agree)."""
    return {key: shader.frames(size, backend=backend).render
            for key, backend in (("cl", "opencl"), ("np", "numpy"), ("gl", "gl"))}


def minimal_gl_loop(shader: Shader, size):
    """An independent lean loop on the same context, written against
    moderngl directly as a GL user would: the exported GLSL compiled once,
    a full-screen triangle drawn, float RGB read back into numpy."""
    from adelta.translate.glsl_export import export_glsl
    from adelta.runtime.gl import VERTEX_DESKTOP, gl_context, shadertoy_uniforms, wrap_desktop

    ctx, (w, h) = gl_context(), size
    with ctx:
        prog = ctx.program(vertex_shader=VERTEX_DESKTOP, fragment_shader=wrap_desktop(export_glsl(shader)))
        vbo = ctx.buffer(np.array([-1.0, -1.0, 3.0, -1.0, -1.0, 3.0], dtype="f4").tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "2f", "in_pos")])
        fbo = ctx.framebuffer(color_attachments=[ctx.texture((w, h), 3, dtype="f4")])
        for name, value in shadertoy_uniforms(w, h).items():   # once: a program keeps its uniforms
            if name in prog:
                prog[name].value = value

    def frame():
        fbo.use()
        vao.render(vertices=3)
        return np.frombuffer(fbo.read(components=3, dtype="f4"), dtype=np.float32).reshape(h, w, 3)
    return frame


class ShaderCases:
    def __init__(self, path: Path, size):
        self.path, self.name = path, path.stem
        self.shader = s = Shader.load(str(path))
        self.size = size
        w, h = size
        self.n_params = s.layout.size
        self.theta = s.layout.init_vector()
        self.gmap_comp = first_geometric(s)
        be = get_backend("opencl")
        t0 = time.perf_counter()
        self.grad_program = s.gradient_program([Wrt(Op.PARAM, i) for i in range(self.n_params)], "adelta")
        self.grad_ir_s = time.perf_counter() - t0
        self.grad_names = [Wrt(Op.PARAM, i).name for i in range(self.n_params)]
        seeds = {c: be.input_array((h, w), np.float32) for c in "rgb"}   # as a fit allocates them
        for plane in seeds.values():
            plane.fill(1.0)
        grad_in = EvalInputs(self.theta, s.uniforms(w, h), seeds=seeds)
        fwd_in = EvalInputs(self.theta, s.uniforms(w, h))
        self.grad_inputs = grad_in
        renders = render_cases(s, size)
        self.cases = {
            "cl": _timed(renders["cl"]),
            "np": _timed(renders["np"]),
            "gl": _timed(renders["gl"]),
            "gl_min": _timed(minimal_gl_loop(s, size)),
            "grad": _timed(lambda: be.evaluate(self.grad_program, w, h, grad_in, reduce=True)),
            # the same gradient with one kernel and lazy 16-pixel blocks (the previous design)
            "grad_block": _timed(lambda: block_runtime().evaluate(self.grad_program, w, h, grad_in,
                                                                  reduce=True)),
            "gmap": _timed(lambda: s.grad(size, self.gmap_comp, backend="opencl")),
            "cl_eval": _timed(lambda: be.evaluate(s.program, w, h, fwd_in)),
            "cl_sums": _timed(lambda: be.evaluate(s.program, w, h, fwd_in, reduce=True)),
        }

    def our_gradient(self) -> np.ndarray:
        w, h = self.size
        out = get_backend("opencl").evaluate(self.grad_program, w, h, self.grad_inputs, reduce=True)
        return np.array([out[n] for n in self.grad_names])


# ---------------------------------------------------------------- peers

class PeerWorker:
    """A JAX or Dr.Jit worker process (benchmarks/peers/worker.py)."""

    def __init__(self, kind: str, log_dir: str):
        self.kind = kind
        env = dict(os.environ)
        env.setdefault("JAX_PLATFORMS", "cpu")
        env.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
        if kind == "drjit":
            path = drjit_llvm_path()
            if path:
                env["DRJIT_LIBLLVM_PATH"] = path
        self.log_path = os.path.join(log_dir, f"{kind}.log")
        self.log = open(self.log_path, "w")
        self.proc = subprocess.Popen([sys.executable, str(PEER_WORKER), kind], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=self.log, text=True, env=env,
                                     cwd=str(ROOT))
        self.error: str | None = None
        self.version = "?"
        reply = self.request({"cmd": "hello"})
        if "error" in reply:
            self.error = reply["error"]
        else:
            self.version = reply["version"]

    def request(self, msg: dict) -> dict:
        if self.proc.poll() is not None:
            return {"error": f"{self.kind} worker exited with status {self.proc.returncode} "
                             f"(see {self.log_path}: {self._log_tail()})"}
        try:
            self.proc.stdin.write(json.dumps(msg) + "\n")
            self.proc.stdin.flush()
            line = self.proc.stdout.readline()
        except (BrokenPipeError, OSError) as exc:
            line = ""
            err = str(exc)
        else:
            err = ""
        if not line:
            self.proc.wait(timeout=10)
            return {"error": f"{self.kind} worker died (status {self.proc.returncode}{', ' + err if err else ''}): "
                             f"{self._log_tail()}"}
        return json.loads(line)

    def _log_tail(self) -> str:
        self.log.flush()
        try:
            text = Path(self.log_path).read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        keep = [ln for ln in text if "Warning" not in ln][-3:]
        return " | ".join(keep)[-600:]

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(json.dumps({"cmd": "quit"}) + "\n")
                self.proc.stdin.flush()
                self.proc.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
        self.log.close()


def peer_call(worker: PeerWorker, shader: str, what: str):
    def run():
        reply = worker.request({"cmd": "time", "shader": shader, "what": what})
        if "error" in reply:
            raise RuntimeError(reply["error"])
        return reply["ms"]
    return run


def setup_peer(worker: PeerWorker, sc: ShaderCases, reference: np.ndarray, ours: np.ndarray, tmp: str) -> dict:
    """Compile (first calls), check against adelta, return the facts."""
    image_path = os.path.join(tmp, f"{worker.kind}-{sc.name}.npy")
    reply = worker.request({"cmd": "setup", "shader": sc.name, "theta": [float(x) for x in sc.theta],
                            "width": sc.size[0], "height": sc.size[1], "image": image_path})
    if "error" in reply:
        return {"error": reply["error"]}
    img = np.load(image_path)
    os.unlink(image_path)
    g = np.asarray(reply["grad"])
    colour = [i for i in range(sc.n_params) if i not in set(sc.shader.dirac_components)]
    differ = float(np.mean(np.any(np.abs(img - reference) > 1e-4, axis=-1))) if img.shape == reference.shape \
        else float("nan")
    rel = (float(np.max(np.abs(g[colour] - ours[colour]) / np.maximum(1.0, np.abs(ours[colour]))))
           if colour else None)
    ref_loss = float(np.sum(reference, dtype=np.float64))
    loss_rel = abs(reply["loss"] - ref_loss) / max(1.0, abs(ref_loss))
    return {"first_render_s": reply["first_render_s"], "first_grad_s": reply["first_grad_s"],
            "loss": reply["loss"], "loss_rel_diff": loss_rel,
            "pixels_differing": differ, "nonzero_grad": int(np.count_nonzero(g)),
            "colour_grad_max_rel_diff": rel, "n_colour": len(colour)}


# ---------------------------------------------------------------- build probe

def build_probe(size, files: list[str]) -> dict:
    """Run in a subprocess: first-call times of a fresh process (cold or
    cached depending on the POCL_CACHE_DIR it was given)."""
    w, h = size
    t0 = time.perf_counter()
    be = get_backend("opencl")
    out = {"runtime_init_s": time.perf_counter() - t0, "cache_dir": os.environ.get("POCL_CACHE_DIR"),
           "shaders": {}}
    for f in files:
        s = Shader.load(f)
        row = {}
        try:
            t0 = time.perf_counter()
            be._emitters[False].emit(s.program, reduce=False, outputs=None)  # codegen alone
            row["codegen_s"] = time.perf_counter() - t0
        except Exception as exc:  # private API: a diagnostic only
            row["codegen_s"] = None
            row["codegen_error"] = str(exc)
        t0 = time.perf_counter()
        s.render(size, backend="opencl")
        row["first_render_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        s.render(size, backend="opencl")
        row["second_render_s"] = time.perf_counter() - t0
        n = s.layout.size
        t0 = time.perf_counter()
        prog = s.gradient_program([Wrt(Op.PARAM, i) for i in range(n)], "adelta")
        row["grad_ir_s"] = time.perf_counter() - t0
        inputs = EvalInputs(s.layout.init_vector(), s.uniforms(w, h),
                            seeds={c: np.ones((h, w), np.float32) for c in "rgb"})
        t0 = time.perf_counter()
        be.evaluate(prog, w, h, inputs, reduce=True)
        row["first_grad_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        be.evaluate(prog, w, h, inputs, reduce=True)
        row["second_grad_s"] = time.perf_counter() - t0
        out["shaders"][Path(f).stem] = row
    return out


def run_build_probes(size, files: list[str]) -> dict:
    """Per shader: a process on a fresh, empty POCL_CACHE_DIR (cold), then
    a second process on the same directory (cached).  One shader per
    directory, since disk/ellipse_circle and ring/ellipse_ring compile to
    the same kernels and would otherwise hit each other's cache."""
    result = {"cold": {"shaders": {}}, "cached": {"shaders": {}}}
    for f in files:
        with tempfile.TemporaryDirectory(prefix="adelta-pocl-cold-") as cache:
            env = dict(os.environ, POCL_CACHE_DIR=cache)
            cmd = [sys.executable, str(Path(__file__).resolve()), "--build-probe",
                   "--size", f"{size[0]}x{size[1]}", "--files", f]
            for label in ("cold", "cached"):
                t0 = time.perf_counter()
                proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=str(ROOT))
                wall = time.perf_counter() - t0
                lines = [ln for ln in proc.stdout.splitlines() if ln.startswith(PROBE_MARK)]
                if proc.returncode != 0 or not lines:
                    result[label]["shaders"][Path(f).stem] = {
                        "error": f"status {proc.returncode}: {proc.stderr.strip()[-800:]}"}
                    continue
                probe = json.loads(lines[-1][len(PROBE_MARK):])
                row = probe["shaders"][Path(f).stem]
                row["runtime_init_s"] = probe["runtime_init_s"]
                row["process_wall_s"] = wall
                result[label]["shaders"][Path(f).stem] = row
    return result


# ---------------------------------------------------------------- the command's own path

COMMAND_BACKENDS = (("cl", "opencl"), ("gl", "gl"), ("np", "numpy"))


def command_path(size, files: list[str], rounds: int, frames: int, tmp: str) -> dict:
    """``adelta render FILE --backend B --repeat FRAMES --timings T``, one
    process per shader and backend, the backends of a shader one after the
    other (``rounds`` times): {shader: {key: (median ms, min ms)}}, the
    median and minimum over the rounds' own figures."""
    out: dict = {}
    if rounds <= 0:
        return out
    runs: dict = {}
    for _ in range(rounds):
        for f in files:
            for key, backend in COMMAND_BACKENDS:
                timings = os.path.join(tmp, "timings.json")
                cmd = [sys.executable, "-m", "adelta.cli", "render", f, "--size", f"{size[0]}x{size[1]}",
                       "--backend", backend, "--repeat", str(frames), "--timings", timings,
                       "-o", os.path.join(tmp, "render.png"), "--quiet"]
                proc = subprocess.run(cmd, capture_output=True, text=True, cwd=str(ROOT))
                slot = runs.setdefault(Path(f).stem, {}).setdefault(key, [])
                if proc.returncode != 0:
                    print(f"# command path {Path(f).stem} {backend}: {proc.stderr.strip()[-300:]}",
                          file=sys.stderr, flush=True)
                    continue
                t = json.loads(Path(timings).read_text())
                slot.append((1e3 * t["median_s"], 1e3 * t["min_s"]))
    for name, by_key in runs.items():
        out[name] = {key: (statistics.median(m for m, _ in v), min(n for _, n in v)) if v else None
                     for key, v in by_key.items()}
        for key in ("gl", "np"):   # the median over the rounds of the round's ratio of medians
            a, b = by_key.get(key, []), by_key.get("cl", [])
            out[name][f"{key}_paired"] = statistics.median(x[0] / y[0] for x, y in zip(a, b)) \
                if a and len(a) == len(b) else None
    return out


# ---------------------------------------------------------------- report

def fmt_ms(st) -> str:
    if st is None:
        return "n/a"
    med, mn = st
    return f"{med:.2f} / {mn:.2f}"


def ratio(num, den):
    """(ratio of medians, ratio of minimums) of num/den."""
    if num is None or den is None:
        return None
    return num[0] / den[0], num[1] / den[1]


def paired_ratio(num: "Case | None", den: "Case | None") -> float | None:
    """The median over the rounds of num's time / den's time in the same
    round: drift of the shared machine between rounds cancels (the ratio of
    medians moved 20% between two runs where this moved 1-5%)."""
    if num is None or den is None or num.error or den.error or len(num.times) != len(den.times):
        return None
    return statistics.median(a / b for a, b in zip(num.times, den.times))


def fmt_ratio(r) -> str:
    if r is None:
        return "n/a"
    return f"{r[0]:.2f}x (min {r[1]:.2f}x)"


def verdict(r, target, at_least=True) -> str:
    if r is None:
        return "n/a"
    ok_med = r[0] >= target if at_least else r[0] <= target
    ok_min = r[1] >= target if at_least else r[1] <= target
    if ok_med and ok_min:
        return "met"
    if ok_med or ok_min:
        return "borderline"
    return "NOT met"


def mps(st, pixels) -> str:
    if st is None:
        return "n/a"
    return f"{pixels / (st[0] * 1e3):.0f} ({pixels / (st[1] * 1e3):.0f})"


def report(meta: dict, stats: dict, extra: dict, builds: dict, peers: dict, pixels: int,
           commands: dict | None = None, by_key: dict | None = None) -> str:
    L = []
    frames = meta["frames"]
    L.append(f"# bench_backends: {meta['size']}, {frames} interleaved rounds, {meta['date']}")
    L.append("")
    L.append(f"Each round runs every case of every shader once, in a random order (seed {meta['seed']}), "
             f"{meta['gap_ms']:g} ms idle before each case; every case had one warm-up call first.")
    L.append("")
    L.append(f"- CPU: {meta['cpu']} ({meta['cores']} cores, shared); Python {meta['python']}")
    L.append(f"- OpenCL: {meta['opencl']}")
    L.append(f"- GL: {meta['gl']}")
    for k in PEERS:
        if k in meta.get("peers", {}):
            L.append(f"- {k}: {meta['peers'][k]}")
    L.append(f"- load average at start {meta['load_start']}, at end {meta['load_end']}; "
             f"measuring took {meta['measure_s']:.0f} s")
    L.append("")
    L.append("Times in ms per frame, `median / min` over the rounds, readback into numpy included.")
    L.append("")
    L.append("## Per-frame times")
    L.append("")
    L.append("| shader | params | IR instrs (forward / gradient) | OpenCL render | numpy render | llvmpipe (GL) render | OpenCL gradient, all params (sums) | same, lazy blocks in one kernel | OpenCL gradient map, 1 comp |")
    L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, st in stats.items():
        L.append(f"| {name} | {extra[name]['n_params']} | {extra[name]['forward_ir']} / {extra[name]['gradient_ir']} | "
                 f"{fmt_ms(st['cl'])} | {fmt_ms(st['np'])} | "
                 f"{fmt_ms(st['gl'])} | {fmt_ms(st['grad'])} | {fmt_ms(st.get('grad_block'))} | "
                 f"{fmt_ms(st['gmap'])} ({extra[name]['gmap_comp']}) |")
    L.append("")
    L.append("## The issue's targets (ratio of medians, ratio of minimums in parentheses)")
    L.append("")
    L.append("`paired`: the median over the rounds of the round's gradient time / the same round's render "
             "time (the machine's drift between rounds cancels).")
    L.append("")
    L.append("| shader | OpenCL vs llvmpipe (>= 2x) | | OpenCL vs numpy (>= 5x) | | gradient / render (<= 3x) | | "
             "gradient / render, paired | gradient map / render | same, paired |")
    L.append("|---|---:|---|---:|---|---:|---|---:|---:|---:|")
    for name, st in stats.items():
        r_gl, r_np = ratio(st["gl"], st["cl"]), ratio(st["np"], st["cl"])
        r_g, r_m = ratio(st["grad"], st["cl"]), ratio(st["gmap"], st["cl"])
        paired = extra[name].get("paired", {})
        fmt_paired = {k: "n/a" if paired.get(k) is None else f"{paired[k]:.2f}x" for k in ("grad", "gmap")}
        L.append(f"| {name} | {fmt_ratio(r_gl)} | {verdict(r_gl, 2)} | {fmt_ratio(r_np)} | {verdict(r_np, 5)} | "
                 f"{fmt_ratio(r_g)} | {verdict(r_g, 3, at_least=False)} | {fmt_paired['grad']} | "
                 f"{fmt_ratio(r_m)} | {fmt_paired['gmap']} |")
    L.append("")
    L.append("## The ratios both ways: benchmark path and command path")
    L.append("")
    L.append("`bench`: the rounds above (`Shader.frames(...).render`, the GL context held current); `gl_min`: an "
             "independent minimal moderngl loop on the same context (exported GLSL compiled once, one triangle "
             "drawn, float RGB read back); `command`: `adelta render FILE --backend B --repeat N --timings T`, "
             "one process per shader and backend, its own median / min (the same call, timed by the command).")
    L.append("")
    L.append("`paired`: the median over the rounds of the round's ratio (bench: of the two cases' times in one "
             "round; command: of the two processes' medians in one round).")
    L.append("")
    L.append("| shader | OpenCL bench | OpenCL command | llvmpipe bench | gl_min | llvmpipe command | numpy bench | "
             "numpy command | llvmpipe / OpenCL, bench | paired | command | paired | "
             "numpy / OpenCL, bench | paired | command | paired |")
    L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    commands = commands or {}
    by_key = by_key or {}

    def fx(v):
        return "n/a" if v is None else f"{v:.2f}x"
    for name, st in stats.items():
        c = commands.get(name, {})
        pg = paired_ratio(by_key.get((name, "gl")), by_key.get((name, "cl")))
        pn = paired_ratio(by_key.get((name, "np")), by_key.get((name, "cl")))
        L.append(f"| {name} | {fmt_ms(st['cl'])} | {fmt_ms(c.get('cl'))} | {fmt_ms(st['gl'])} | "
                 f"{fmt_ms(st.get('gl_min'))} | {fmt_ms(c.get('gl'))} | {fmt_ms(st['np'])} | {fmt_ms(c.get('np'))} | "
                 f"{fmt_ratio(ratio(st['gl'], st['cl']))} | {fx(pg)} | {fmt_ratio(ratio(c.get('gl'), c.get('cl')))} | "
                 f"{fx(c.get('gl_paired'))} | {fmt_ratio(ratio(st['np'], st['cl']))} | {fx(pn)} | "
                 f"{fmt_ratio(ratio(c.get('np'), c.get('cl')))} | {fx(c.get('np_paired'))} |")
    L.append("")
    L.append("## Throughput (megapixels per second, from the median; from the minimum in parentheses)")
    L.append("")
    L.append("| shader | OpenCL render | OpenCL gradient, all params | OpenCL gradient map | llvmpipe render | numpy render |")
    L.append("|---|---:|---:|---:|---:|---:|")
    for name, st in stats.items():
        L.append(f"| {name} | {mps(st['cl'], pixels)} | {mps(st['grad'], pixels)} | {mps(st['gmap'], pixels)} | "
                 f"{mps(st['gl'], pixels)} | {mps(st['np'], pixels)} |")
    L.append("")
    L.append("## Where the OpenCL render time goes")
    L.append("")
    L.append("`evaluate` = `get_backend('opencl').evaluate(program, ...)`: kernel + three planes (bottom row first) "
             "handed back; `sums` = the same with `reduce=True` (kernel with no image writes or readback); "
             "`render` (`Shader.frames(...).render`) asks for the r, g, b planes and hands them back as one HxWx3 view (no copy).")
    L.append("")
    L.append("| shader | render | evaluate (3 planes) | sums only | render - evaluate | llvmpipe | llvmpipe / evaluate |")
    L.append("|---|---:|---:|---:|---:|---:|---:|")
    for name, st in stats.items():
        if st["cl"] and st["cl_eval"]:
            gap = f"{st['cl'][0] - st['cl_eval'][0]:.2f}"
        else:
            gap = "n/a"
        L.append(f"| {name} | {fmt_ms(st['cl'])} | {fmt_ms(st['cl_eval'])} | {fmt_ms(st['cl_sums'])} | {gap} | "
                 f"{fmt_ms(st['gl'])} | {fmt_ratio(ratio(st['gl'], st['cl_eval']))} |")
    if peers:
        L.append("")
        L.append("## Peers: JAX and Dr.Jit transcriptions (hard selects: AD gives zero for geometric parameters; "
                 "speed peers, not method peers)")
        L.append("")
        L.append("Forward: HxWx3 image read back into numpy (JAX: three planes out of the jit, stacked on the "
                 "host). Gradient: the loss L = sum(R+G+B) and dL / d all parameters (value and vector read "
                 "back), against our gradient in the fitting form (`grad` above, sums of all components). "
                 "`peer / ours` > 1 means adelta is faster. celtic_knot has only geometric parameters, so the "
                 "peers' gradient is identically zero and their 'gradient' is the forward pass and a sum.")
        L.append("")
        L.append("| shader | JAX forward | JAX gradient | Dr.Jit forward | Dr.Jit gradient | JAX / ours, forward | "
                 "JAX / ours, gradient | Dr.Jit / ours, forward | Dr.Jit / ours, gradient |")
        L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        for name, st in stats.items():
            cells = [fmt_ms(st.get(k)) for k in ("jax_fwd", "jax_grad", "drjit_fwd", "drjit_grad")]
            rr = [fmt_ratio(ratio(st.get(f"{p}_{w}"), st["cl" if w == "fwd" else "grad"]))
                  for p in PEERS for w in ("fwd", "grad")]
            L.append(f"| {name} | " + " | ".join(cells) + " | " + " | ".join(rr) + " |")
        L.append("")
        L.append("| shader | JAX forward MP/s | JAX gradient MP/s | Dr.Jit forward MP/s | Dr.Jit gradient MP/s |")
        L.append("|---|---:|---:|---:|---:|")
        for name, st in stats.items():
            L.append(f"| {name} | " + " | ".join(mps(st.get(k), pixels)
                                               for k in ("jax_fwd", "jax_grad", "drjit_fwd", "drjit_grad")) + " |")
        L.append("")
        L.append("Peer checks: share of pixels differing from adelta's numpy render by more than 1e-4; "
                 "gradient components that are nonzero (ours: Aδ, all nonzero where the shader depends on them); "
                 "largest relative difference from ours on the colour (non-Dirac) components (Aδ's estimate differs "
                 "from a pixel count where rings cross); first-call (compile) times (Dr.Jit also keeps an on-disk "
                 "kernel cache, ~/.drjit, so its first call may be a cache hit).")
        L.append("")
        L.append("| shader | peer | pixels differing | loss rel diff | nonzero gradient comps (peer / ours / all) | colour-grad max rel diff | first forward (s) | first gradient (s) |")
        L.append("|---|---|---:|---:|---:|---:|---:|---:|")
        for name in stats:
            for p in PEERS:
                info = peers.get(p, {}).get(name)
                if info is None:
                    continue
                if "error" in info:
                    L.append(f"| {name} | {p} | error: {info['error'][:300]} | | | | | |")
                    continue
                rel = "n/a (no colour params)" if info["colour_grad_max_rel_diff"] is None \
                    else f"{info['colour_grad_max_rel_diff']:.1e}"
                L.append(f"| {name} | {p} | {info['pixels_differing']:.1e} | {info['loss_rel_diff']:.1e} | "
                         f"{info['nonzero_grad']} / "
                         f"{extra[name]['ours_nonzero']} / {extra[name]['n_params']} | {rel} | "
                         f"{info['first_render_s']:.2f} | {info['first_grad_s']:.2f} |")
    L.append("")
    L.append("## Kernel build time (first call in a fresh process; POCL_CACHE_DIR a fresh temporary directory "
             "for `cold`, the same directory again for `cached`)")
    L.append("")
    cold, cached = builds.get("cold", {}), builds.get("cached", {})
    L.append("One shader per fresh cache directory. `first render` = `shader.render` in a new process after the "
             "OpenCL runtime is up (codegen, PoCL build and link, first launch); `warm` = the second call in the "
             "cached process; `process` = the whole probe process (imports, parse, runtime init, both first calls "
             "and warm calls).")
    L.append("")
    L.append("| shader | runtime init (s) | codegen (s) | first render cold (s) | first render cached (s) | warm render (s) | gradient IR (s) | first gradient cold (s) | first gradient cached (s) | warm gradient (s) | process cold / cached (s) |")
    L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    cs, ks = cold.get("shaders", {}), cached.get("shaders", {})

    def g(d, k):
        v = d.get(k)
        return "n/a" if v is None else f"{v:.3f}"
    for name in stats:
        c, k = cs.get(name, {}), ks.get(name, {})
        if "error" in c or "error" in k:
            L.append(f"| {name} | probe failed: {(c.get('error') or k.get('error'))[:300]} |||||||||")
            continue
        L.append(f"| {name} | {g(c, 'runtime_init_s')} | {g(c, 'codegen_s')} | {g(c, 'first_render_s')} | "
                 f"{g(k, 'first_render_s')} | {g(k, 'second_render_s')} | {g(c, 'grad_ir_s')} | "
                 f"{g(c, 'first_grad_s')} | {g(k, 'first_grad_s')} | {g(k, 'second_grad_s')} | "
                 f"{c.get('process_wall_s', 0):.1f} / {k.get('process_wall_s', 0):.1f} |")
    return "\n".join(L)


# ---------------------------------------------------------------- main

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--frames", type=int, default=30, help="interleaved rounds (frames per case)")
    ap.add_argument("--peers", action="store_true", help="also time the JAX and Dr.Jit transcriptions")
    ap.add_argument("--json", metavar="OUT", help="write every figure and raw time to OUT")
    ap.add_argument("--only", nargs="*", help="corpus stems to run (default: all corpus/*.adsl)")
    ap.add_argument("--no-build", action="store_true", help="skip the cold/cached build probes")
    ap.add_argument("--gap-ms", type=float, default=2.0, help="idle time before each case (lets thread pools go idle)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the per-round case order")
    ap.add_argument("--command-rounds", type=int, default=3,
                    help="rounds of `adelta render --repeat --timings` processes per shader and backend (0: skip)")
    ap.add_argument("--command-frames", type=int, default=20, help="--repeat of those processes")
    ap.add_argument("--build-probe", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--files", nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    size = parse_size(args.size)
    w, h = size

    if args.build_probe:
        print(PROBE_MARK + json.dumps(build_probe(size, args.files)), flush=True)
        return 0

    files = sorted((ROOT / "corpus").glob("*.adsl")) + [ROOT / path for path in HELD_OUT]
    if args.only:
        files = [f for f in files if f.stem in args.only]
    from adelta.runtime.gl import gl_context, renderer

    be = get_backend("opencl")
    ctx = gl_context()
    meta = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "cpu": cpu_model(),
            "cores": os.cpu_count(), "python": platform.python_version(), "size": f"{w}x{h}",
            "frames": args.frames, "gap_ms": args.gap_ms, "seed": args.seed, "load_start": loadavg(),
            "opencl": f"{be.device.name}, {be.platform.version}",
            "gl": f"{ctx.info['GL_RENDERER']}, {ctx.info['GL_VERSION']}", "peers": {}}
    print(f"# {meta['date']} {meta['cpu']}: setting up {len(files)} shaders", file=sys.stderr, flush=True)

    tmp = tempfile.mkdtemp(prefix="adelta-bench-")
    shaders: list[ShaderCases] = []
    cases: list[Case] = []
    extra: dict = {}
    for f in files:
        sc = ShaderCases(f, size)
        shaders.append(sc)
        for key, fn in sc.cases.items():
            cases.append(Case(sc.name, key, fn))
    workers: dict[str, PeerWorker] = {}
    peer_info: dict = {}
    if args.peers:
        for kind in PEERS:
            wk = PeerWorker(kind, tmp)
            workers[kind] = wk
            meta["peers"][kind] = wk.version if wk.error is None else f"unavailable: {wk.error}"
            peer_info[kind] = {}
            print(f"# peer {kind}: {meta['peers'][kind]}", file=sys.stderr, flush=True)

    # The GL context stays current through the warm-up and the rounds, as in
    # a GL application and in `adelta render --backend gl --repeat`.
    gl_hold = contextlib.ExitStack()
    gl_hold.enter_context(renderer().current())
    # warm-up: every case once (kernel builds, GL compile); checks
    for case in cases:
        try:
            case.first_ms = case.run()
        except Exception as exc:
            case.error = f"{type(exc).__name__}: {exc}"
            print(f"# {case.shader} {case.key}: {case.error}", file=sys.stderr, flush=True)
    for sc in shaders:
        ours = sc.our_gradient()
        reference = sc.shader.render(size, backend="numpy")
        extra[sc.name] = {"n_params": sc.n_params, "gmap_comp": sc.gmap_comp, "grad_ir_s": sc.grad_ir_s,
                          "ours_nonzero": int(np.count_nonzero(ours)),
                          "forward_ir": len(sc.shader.program), "gradient_ir": len(sc.grad_program)}
        for kind, wk in workers.items():
            if wk.error is not None:
                continue
            info = setup_peer(wk, sc, reference, ours, tmp)
            peer_info[kind][sc.name] = info
            if "error" in info:
                print(f"# peer {kind} {sc.name}: {info['error']}", file=sys.stderr, flush=True)
                continue
            for what, key in (("render", "fwd"), ("grad", "grad")):
                case = Case(sc.name, f"{kind}_{key}", peer_call(wk, sc.name, what))
                try:
                    case.first_ms = case.run()
                except Exception as exc:
                    case.error = str(exc)
                cases.append(case)
    # Every round runs every case once, in a fresh random order (seeded), so
    # that no case always follows the same one (a peer's thread pool still
    # spinning, a cache just flushed by a large image), with --gap-ms of
    # idle time before each case.
    rng = np.random.default_rng(args.seed)

    print(f"# measuring {args.frames} rounds of {len(cases)} cases", file=sys.stderr, flush=True)
    t_start = time.perf_counter()
    gap = args.gap_ms / 1e3
    for rnd in range(args.frames):
        for k in rng.permutation(len(cases)):
            case = cases[k]
            if case.error:
                continue
            if gap:
                time.sleep(gap)
            try:
                case.times.append(case.run())
            except Exception as exc:
                case.error = f"{type(exc).__name__}: {exc}"
                print(f"# {case.shader} {case.key}: {case.error}", file=sys.stderr, flush=True)
        if rnd % 5 == 4:
            print(f"#   round {rnd + 1}/{args.frames}, {time.perf_counter() - t_start:.0f} s, "
                  f"load {loadavg()}", file=sys.stderr, flush=True)
    meta["measure_s"] = time.perf_counter() - t_start
    meta["load_end"] = loadavg()
    gl_hold.close()
    for wk in workers.values():
        wk.close()
    commands = command_path(size, [str(f) for f in files], args.command_rounds, args.command_frames, tmp)

    builds = {} if args.no_build else run_build_probes(size, [str(f) for f in files])

    stats = {sc.name: {key: None for key in OURS + tuple(f"{p}_{k}" for p in PEERS for k in ("fwd", "grad"))}
             for sc in shaders}
    for case in cases:
        stats[case.shader][case.key] = case.stats()
    by_key = {(c.shader, c.key): c for c in cases}
    for sc in shaders:
        extra[sc.name]["paired"] = {key: paired_ratio(by_key.get((sc.name, key)), by_key.get((sc.name, "cl")))
                                    for key in ("grad", "gmap")}
    text = report(meta, stats, extra, builds, peer_info if args.peers else {}, w * h, commands, by_key)
    print(text)
    errors = [f"{c.shader} {c.key}: {c.error}" for c in cases if c.error]
    if errors:
        print("\nErrors:\n" + "\n".join(f"- {e}" for e in errors))
    if args.json:
        data = {"meta": meta, "extra": extra, "builds": builds, "peers": peer_info, "commands": commands,
                "cases": [{"shader": c.shader, "case": c.key, "first_ms": c.first_ms, "times_ms": c.times,
                           "median_ms": c.stats()[0] if c.times else None,
                           "min_ms": c.stats()[1] if c.times else None, "error": c.error} for c in cases]}
        Path(args.json).write_text(json.dumps(data, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
