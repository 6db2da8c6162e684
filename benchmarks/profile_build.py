"""Where a shader's cold build time goes: the Python front end (parse;
elaborate, which lowers, inlines and unrolls), the gradient transform,
OpenCL C emission, PoCL's ``clBuildProgram`` (its Clang front end and
LLVM passes) and the first launch (PoCL compiles and links the work-group
function for the launch's local size there), each for the render kernel
and for the fitting gradient; then the same builds again with the kernel
cache warm.

    .venv/bin/python benchmarks/profile_build.py [--size 64x64] [--tree DIR]... [SHADER...]

SHADER is a corpus stem (``celtic_knot``, ``raymarch/tf_logo_march``) or a
path; the default is the long corpus shaders (the ray marches and
celtic_knot).  Each shader runs in a fresh process with a fresh, empty
PoCL kernel cache (``POCL_CACHE_DIR`` set to a temporary directory:
PoCL's cache is the only kernel cache across processes; pyopencl leaves
caching to PoCL), then in a second fresh process over the same cache (the
``warm`` columns: what editing a value or a range costs, and every later
run).  The parser's own table cache (``~/.cache/adelta/parser``) is left
as it is (warm after the first run of adelta on the machine).

The gradient is the fitting form (``adelta fit``'s ``Problem``): every
parameter component, random variables on the free Dirac components,
``reduce=True``; the render is ``render``'s (outputs r, g, b).  ``emit``
and ``clBuild`` add up every kernel of the program (a split gradient has
an eager kernel and its edge kernels, ``adelta.emit.opencl``); ``launch``
is the first evaluation less its emission and builds, less a second
(warm) evaluation: PoCL's per-launch compilation; ``helpers`` the
runtime's own compaction and sum kernels, built first.  Times are wall-clock
seconds of one run; the machine is shared, so compare columns of one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the checkout profiled (``--tree``); this one by default
sys.path.insert(0, os.environ.get("ADELTA_PROFILE_TREE", str(ROOT)))

LONG_SHADERS = ["raymarch/sphere_cast", "raymarch/sphere_march", "raymarch/box_march",
                "raymarch/tf_logo_march", "raymarch/siggraph_logo", "celtic_knot"]


def shader_path(name: str) -> Path:
    path = Path(name)
    return path if path.suffix else ROOT / "corpus" / f"{name}.adsl"


def measure(path: str, size: tuple[int, int]) -> dict:
    """The phases of one shader in this process (run by ``--one``)."""
    import numpy as np

    t = {}

    def lap(name, start):
        t[name] = t.get(name, 0.0) + time.perf_counter() - start

    start = time.perf_counter()
    from adelta.api import Shader
    from adelta.diagnostics import SourceFile
    from adelta.emit.opencl.prelude import compact_source, sum_source
    from adelta.ir.ops import Op
    from adelta.parser import parse_file
    from adelta.runtime.backend import EvalInputs
    from adelta.runtime.opencl import OpenCLRuntime
    from adelta.sema.lower import elaborate
    from adelta.transform.gradient import Wrt
    lap("import", start)
    import adelta
    assert Path(adelta.__file__).resolve().parents[1] == Path(os.environ.get("ADELTA_PROFILE_TREE", ROOT)).resolve()

    start = time.perf_counter()
    unit = parse_file(path)
    lap("parse", start)
    start = time.perf_counter()
    elaborated = elaborate(unit)
    lap("elaborate", start)
    shader = Shader(SourceFile(path, Path(path).read_text()), unit, elaborated)

    start = time.perf_counter()
    rv = shader.random_variable_components
    wrt = [Wrt(Op.PARAM, i) for i in range(shader.layout.size)] + [Wrt(Op.SCALE, i) for i in rv]
    gradient = shader.gradient_program(wrt, "adelta", bool(rv)) if wrt else None
    lap("transform", start)

    start = time.perf_counter()
    runtime = OpenCLRuntime()
    lap("runtime", start)
    # the runtime's own kernels (a gradient's compaction and sums), built
    # here so that the first launch's time is the program's alone
    start = time.perf_counter()
    runtime._helper_kernel(compact_source(runtime.vector_width), "adelta_compact")
    runtime._helper_kernel(sum_source("float"), "adelta_sum_columns")
    lap("helpers", start)

    # time every emission and every clBuildProgram the runtime does
    kind = {"now": None}
    sizes: dict = {}
    for fp64, emitter in runtime._emitters.items():
        def timed_emit(program, _emit=emitter.emit, **kw):
            s = time.perf_counter()
            out = _emit(program, **kw)
            lap(f"{kind['now']}.emit", s)
            return out
        emitter.emit = timed_emit
    original_build = runtime.build

    def timed_build(source, *a, **kw):
        s = time.perf_counter()
        out = original_build(source, *a, **kw)
        lap(f"{kind['now']}.clbuild", s)
        sizes[kind["now"]] = sizes.get(kind["now"], 0) + len(source.text)
        kernels = f"{kind['now']}.kernels"
        t[kernels] = t.get(kernels, 0) + 1
        return out
    runtime.build = timed_build

    w, h = size
    scales = shader.default_scales()
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), scales=scales,
                        seeds={c: np.ones((h, w), np.float32) for c in "rgb"})
    jobs = [("render", shader.program, dict(outputs=["r", "g", "b"]))]
    if gradient is not None:
        jobs.append(("grad", gradient, dict(reduce=True)))
    for name, program, kw in jobs:
        kind["now"] = name
        start = time.perf_counter()
        runtime.evaluate(program, w, h, inputs, **kw)
        first = time.perf_counter() - start
        start = time.perf_counter()
        runtime.evaluate(program, w, h, inputs, **kw)
        again = time.perf_counter() - start
        t[f"{name}.launch"] = max(0.0, first - again - sum(t.get(f"{name}.{p}", 0.0)
                                                           for p in ("emit", "clbuild")))
        t[f"{name}.instrs"] = len(program)
        t[f"{name}.chars"] = sizes.get(name, 0)
    return t


def run_one(path: Path, size: str, cache: str, tree: Path = ROOT) -> dict:
    env = dict(os.environ, POCL_CACHE_DIR=cache, ADELTA_PROFILE_TREE=str(tree))
    out = subprocess.run([sys.executable, __file__, "--one", str(path), "--size", size],
                         env=env, capture_output=True, text=True, timeout=3600)
    if out.returncode:
        raise SystemExit(f"{path}: failed\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("shaders", nargs="*", default=LONG_SHADERS)
    ap.add_argument("--size", default="64x64")
    ap.add_argument("--tree", action="append", type=Path,
                    help="profile the adelta checkout at DIR instead of this one; repeated, each "
                         "shader is profiled in each tree in turn (a before/after in one run)")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    size = tuple(int(v) for v in args.size.lower().split("x"))
    if args.one:
        print(json.dumps(measure(args.one, size)))
        return 0
    load = os.getloadavg()[0]
    print(f"# cold builds, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, size {args.size}, "
          f"load {load:.2f} at start\n")
    print("seconds; `cold`: fresh PoCL cache, `warm`: a second process over the same cache. "
          "instrs: IR instructions (render program / fitting gradient program); "
          "kB: OpenCL C of all the program's kernels.\n")
    print("| shader | instrs | kB | parse | elaborate | transform | emit render / grad | "
          "clBuild render / grad | launch render / grad | helpers | cold total | warm clBuild+launch | warm total |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    trees = args.tree or [ROOT]
    for name, tree in ((name, tree) for name in args.shaders for tree in trees):
        path = shader_path(name)
        with tempfile.TemporaryDirectory(prefix="adelta-profile-pocl-") as cache:
            cold = run_one(path, args.size, cache, tree)
            warm = run_one(path, args.size, cache, tree)
        if len(trees) > 1:
            name = f"{name} ({tree})"

        def g(t, key):
            return t.get(key, 0.0)

        def total(t):
            return sum(v for k, v in t.items() if k.split(".")[-1] in ("emit", "clbuild", "launch")) + \
                g(t, "helpers") + g(t, "parse") + g(t, "elaborate") + g(t, "transform")

        warm_build = g(warm, "helpers") + sum(g(warm, f"{k}.{p}") for k in ("render", "grad")
                                               for p in ("clbuild", "launch"))
        print(f"| {name} | {int(g(cold, 'render.instrs'))} / {int(g(cold, 'grad.instrs'))} "
              f"| {g(cold, 'render.chars') / 1e3:.0f} / {g(cold, 'grad.chars') / 1e3:.0f} "
              f"| {g(cold, 'parse'):.2f} | {g(cold, 'elaborate'):.2f} | {g(cold, 'transform'):.2f} "
              f"| {g(cold, 'render.emit'):.2f} / {g(cold, 'grad.emit'):.2f} "
              f"| {g(cold, 'render.clbuild'):.2f} / {g(cold, 'grad.clbuild'):.2f} "
              f"| {g(cold, 'render.launch'):.2f} / {g(cold, 'grad.launch'):.2f} "
              f"| {g(cold, 'helpers'):.2f} "
              f"| {total(cold):.1f} | {warm_build:.2f} | {total(warm):.1f} |", flush=True)
    print(f"\nload {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
