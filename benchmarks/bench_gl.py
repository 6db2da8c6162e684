"""Render timings of the OpenGL backend (adelta.runtime.gl.render_gl).

    .venv/bin/python benchmarks/bench_gl.py [--size 512x512] [--repeat 20] [--numpy]

For every corpus shader: the first call (export + GL compile, desktop and
GLSL ES strictness check), then the median and minimum of ``--repeat``
frames of ``gl_frames(...).render`` with the context held current (the lean
per-frame path ``render --repeat --timings`` times: draw, float RGB readback
into numpy, HxWx3 float32, top row first), and the median of one-shot
``render_gl`` calls when
the parameter values change every frame: ``uniforms`` (one program, values
set as uniforms) and ``const`` (a new export and compile per frame, as the
pasteable form needs).  ``--numpy`` adds the numpy backend for comparison.
Times are milliseconds per frame.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from adelta.api import Shader, parse_size  # noqa: E402
from adelta.runtime.gl import gl_context, gl_frames, render_gl  # noqa: E402


def _times(fn, n):
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="512x512")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--numpy", action="store_true", help="also time the numpy backend (5 frames)")
    ap.add_argument("--changing", type=int, default=5,
                    help="frames with new parameter values per frame (0: skip)")
    args = ap.parse_args(argv)
    size = parse_size(args.size)
    ctx = gl_context()
    print(f"# gl_frames(...).render at {size[0]}x{size[1]}, {args.repeat} frames, with readback; "
          f"{ctx.info['GL_RENDERER']}, {ctx.info['GL_VERSION']}")
    files = sorted((ROOT / "corpus").glob("*.adsl")) + sorted((ROOT / "corpus").glob("*.glsl"))
    head = f"{'shader':<18} {'first':>9} {'median':>9} {'min':>9}"
    if args.changing:
        head += f" {'uniforms':>9} {'const':>9}"
    if args.numpy:
        head += f" {'numpy':>9} {'speedup':>8}"
    print(head)
    print("-" * len(head))
    for path in files:
        shader = Shader.load(str(path))
        t0 = time.perf_counter()
        render_gl(shader, size)
        first = time.perf_counter() - t0
        with gl_frames(shader, size) as frames:
            med = _times(frames.render, args.repeat)
        row = (f"{path.stem:<18} {1e3 * first:9.2f} {1e3 * statistics.median(med):9.2f} "
               f"{1e3 * min(med):9.2f}")
        if args.changing:
            rng = np.random.default_rng(0)
            base = shader.layout.init_vector()
            vecs = [base + rng.uniform(-1e-3, 1e-3, base.size) for _ in range(args.changing + 1)]
            render_gl(shader, size, vecs[0], uniforms=True)
            it = iter(vecs[1:])
            uni = _times(lambda: render_gl(shader, size, next(it), uniforms=True), args.changing)
            it = iter(vecs[1:])
            const = _times(lambda: render_gl(shader, size, next(it)), args.changing) \
                if shader.params else uni
            row += f" {1e3 * statistics.median(uni):9.2f} {1e3 * statistics.median(const):9.2f}"
        if args.numpy:
            shader.render(size)
            nt = _times(lambda: shader.render(size), 5)
            row += f" {1e3 * statistics.median(nt):9.2f} {statistics.median(nt) / statistics.median(med):7.1f}x"
        print(row, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
