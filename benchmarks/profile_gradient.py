"""Where a gradient's time goes: the device time of each kernel of one
evaluation (OpenCL profiling events), the gaps between them, and the host's
time before the first launch and after the last kernel, as medians over
rounds; with the split's edge-pixel counts per list.

    .venv/bin/python benchmarks/profile_gradient.py [--size 512x512] [--rounds 30] [--maps] SHADER...

SHADER is a corpus stem (``olympic_rings10``) or a path.  The gradient is
the fitting form of ``bench_backends.py`` (every parameter component, seeds
of ones, ``reduce=True``); ``--maps`` profiles the per-pixel map of one
component instead (the first geometric one, as ``bench_backends.py``'s
``gmap``).
A probe, not a benchmark: the profiling queue and the per-call event
reads slow the host side a little, so compare its figures with each other,
and take totals from ``bench_backends.py``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from adelta.api import Shader, parse_size  # noqa: E402
from adelta.runtime.backend import EvalInputs  # noqa: E402
from adelta.ir.ops import Op  # noqa: E402
from adelta.runtime.opencl import OpenCLRuntime  # noqa: E402
from adelta.transform.gradient import Wrt  # noqa: E402


def shader_path(name: str) -> Path:
    path = Path(name)
    return path if path.suffix else ROOT / "corpus" / f"{name}.adsl"


def profile(runtime: OpenCLRuntime, path: Path, size, rounds: int, maps: bool) -> list[str]:
    shader = Shader.load(str(path))
    w, h = size
    components = range(shader.layout.size)
    if maps:   # one component's map, as ``adelta grad`` computes (the first geometric one)
        components = (shader.dirac_components or [0])[:1]
    program = shader.gradient_program([Wrt(Op.PARAM, i) for i in components], "adelta")
    seeds = {c: runtime.input_array((h, w), np.float32) for c in "rgb"}
    for plane in seeds.values():
        plane.fill(1.0)
    inputs = EvalInputs(shader.values(), shader.uniforms(w, h), seeds=seeds)
    for _ in range(3):   # builds and first launches
        runtime.evaluate(program, w, h, inputs, reduce=not maps)
    rows: dict[str, list[float]] = defaultdict(list)
    for _ in range(rounds):
        runtime.trace.clear()
        start = time.perf_counter()
        runtime.evaluate(program, w, h, inputs, reduce=not maps)
        total = time.perf_counter() - start
        events = [(name, ev.profile.queued, ev.profile.start, ev.profile.end) for name, ev in runtime.trace]
        first_start, last_end = events[0][2], events[-1][3]
        rows["total (host clock)"].append(total * 1e3)
        rows["device, first start to last end"].append((last_end - first_start) / 1e6)
        previous_end = None
        for name, _, begin, end in events:
            rows[f"  {name}"].append((end - begin) / 1e6)
            if previous_end is not None:
                rows[f"    gap before {name}"].append(max(0, begin - previous_end) / 1e6)
            previous_end = end
        rows["host before the first kernel starts, and after the last ends"].append(
            total * 1e3 - (last_end - first_start) / 1e6)
    source = runtime.kernel_source(program, reduce=not maps)
    lines = [f"## {path.stem} at {w}x{h}, {'maps' if maps else 'sums'}, {rounds} rounds (ms, medians)", "",
             "| what | ms |", "|---|---:|"]
    lines += [f"| {key} | {statistics.median(values):.3f} |" for key, values in rows.items()]
    kernels = [] if source.edges is None else [source.edges] + list(source.axis_edges)
    lines += ["", f"edge kernels: {', '.join(k.name for k in kernels) or 'none (one kernel)'}" +
              (f", {source.class_edges.name} ({source.n_classes} classes)" if source.class_edges else "")]
    counts = {name: n for name, n in runtime.edge_counts().items() if n and name != "class vectors"}
    if counts:
        total = sum(counts.values())
        lines.append(f"edge pixels: {total} ({100 * total / (w * h):.1f}% of the image), lists " +
                     " / ".join(f"{name} {n} ({100 * n / max(1, total):.0f}%)" for name, n in counts.items()))
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("shaders", nargs="+")
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--maps", action="store_true", help="the per-pixel maps instead of the sums")
    args = ap.parse_args(argv)
    runtime = OpenCLRuntime(profile=True)
    for name in args.shaders:
        print("\n".join(profile(runtime, shader_path(name), parse_size(args.size), args.rounds, args.maps)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
