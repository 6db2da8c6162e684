"""Front-end and numpy-backend figures for BENCHMARKS.md.

- parse-to-IR time (parse, check, lower) of every corpus shader, cold (first
  parse in the process, including the Lark parser construction) and warm
  (median of 5);
- numpy reference backend: render time and Aδ gradient time (all parameter
  components in one program, seeded, reduced) and their ratio, at 256x256.

Run: .venv/bin/python benchmarks/bench_numpy.py
"""

from __future__ import annotations

import datetime
import glob
import platform
import statistics
import time

import numpy as np

from adelta.api import Shader
from adelta.runtime.backend import EvalInputs
from adelta.ir.ops import Op
from adelta.transform.gradient import Wrt


def _cpu():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main():
    print(f"# {datetime.date.today()} on {_cpu()}, {platform.python_version()}")
    files = sorted(glob.glob("corpus/*.adsl")) + ["corpus/shadertoy_plain.glsl"]
    print("\n| shader | IR instrs | cold parse-to-IR (s) | warm (s) |")
    print("|---|---|---|---|")
    first = True
    for f in files:
        t0 = time.perf_counter()
        s = Shader.load(f)
        cold = time.perf_counter() - t0
        warm = []
        for _ in range(5):
            t0 = time.perf_counter()
            Shader.load(f)
            warm.append(time.perf_counter() - t0)
        label = " (incl. Lark grammar build)" if first else ""
        first = False
        print(f"| {f} | {len(s.program)} | {cold:.3f}{label} | {statistics.median(warm):.4f} |")

    size = (256, 256)
    print(f"\n| shader ({size[0]}x{size[1]}, numpy fp32) | render (ms) | Aδ gradient, all params (ms) | ratio |")
    print("|---|---|---|---|")
    for f in files:
        s = Shader.load(f)
        if not s.params:
            continue
        w, h = size
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            s.render(size, backend="numpy")
            times.append(time.perf_counter() - t0)
        render = statistics.median(times)
        wrt = [Wrt(Op.PARAM, i) for i in range(s.layout.size)]
        prog = s.gradient_program(wrt, "adelta")
        seeds = {c: np.ones((h, w), np.float32) for c in "rgb"}
        from adelta.api import get_backend
        be = get_backend("numpy")
        inputs = EvalInputs(s.layout.init_vector(), s.uniforms(w, h), seeds=seeds)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            be.evaluate(prog, w, h, inputs, reduce=True)
            times.append(time.perf_counter() - t0)
        grad = statistics.median(times)
        print(f"| {f} | {render * 1e3:.1f} | {grad * 1e3:.1f} | {grad / render:.1f}x |")


if __name__ == "__main__":
    main()
