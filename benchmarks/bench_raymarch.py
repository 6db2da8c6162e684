"""Gradient cost against render for the ray-marched corpus shaders.

Per shader at 256x256: render (with readback), Aδ gradient of all
parameter components reduced over the image (one program), on the OpenCL
and numpy backends, median of 5 after a warm-up (kernel build excluded).
Run: .venv/bin/python benchmarks/bench_raymarch.py
"""

from __future__ import annotations

import datetime
import glob
import statistics
import time

import numpy as np

from adelta.api import Shader, get_backend
from adelta.runtime.backend import EvalInputs
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt


def median_time(fn, n=5):
    fn()
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main():
    size = (256, 256)
    w, h = size
    print(f"# {datetime.date.today()}, {w}x{h}, fp32")
    print("| shader | backend | forward IR | gradient IR | render (ms) | gradient (ms) | ratio |")
    print("|---|---|---|---|---|---|---|")
    for f in sorted(glob.glob("corpus/raymarch/*.adsl")):
        s = Shader.load(f)
        wrt = [Wrt(Op.PARAM, i) for i in range(s.layout.size)]
        prog = s.gradient_program(wrt, "adelta")
        seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
        inputs = EvalInputs(s.layout.init_vector(), s.uniforms(w, h), seeds=seeds)
        for backend in ("opencl", "numpy"):
            be = get_backend(backend)
            render = median_time(lambda: s.render(size, backend=backend))
            grad = median_time(lambda: be.evaluate(prog, w, h, inputs, reduce=True), n=3)
            print(f"| {f} | {backend} | {len(s.program)} | {len(prog)} | {render * 1e3:.1f} | "
                  f"{grad * 1e3:.1f} | {grad / render:.1f}x |")


if __name__ == "__main__":
    main()
