"""Fit methods at the same wall-clock budget, and iterations per second.

Olympic rings (corpus/olympic_rings.adsl, 40 parameters) against the real
target targets/olympic_rings.png at 960x480, from a perturbed start (the
file's values already match the target), OpenCL backend, one restart each,
the same time budget for adelta (ours), plain AD, FD and SPSA.
Run: .venv/bin/python benchmarks/bench_fit_methods.py [--budget S] [--size WxH]
"""

from __future__ import annotations

import argparse
import datetime
import json
import tempfile

import numpy as np

from adelta.api import Shader
from adelta.fit import fit


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=30.0)
    ap.add_argument("--size", default="960x480")
    ap.add_argument("--shader", default="corpus/olympic_rings.adsl")
    ap.add_argument("--target", default="targets/olympic_rings.png")
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    shader = Shader.load(args.shader)
    rng = np.random.default_rng(7)
    lo, hi = shader.layout.lo_hi()
    init = shader.layout.init_vector()
    width = np.where(np.isnan(hi - lo), 0.0, hi - lo)
    start = init + rng.uniform(-0.04, 0.04, size=init.size) * width
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump(shader.layout.values_dict(start), fh)
        init_path = fh.name
    print(f"# {datetime.date.today()}: {args.shader} vs {args.target} at {w}x{h}, "
          f"{args.budget:g} s per method, one restart, OpenCL")
    print("| method | iterations | it/s | start L2 | final L2 |")
    print("|---|---|---|---|---|")
    for method in ("adelta", "ad", "fd", "spsa"):
        res = fit(args.shader, args.target, None, size=(w, h), iters=100000, restarts=1, seed=0,
                  method=method, time_budget=args.budget, init=init_path, backend="opencl",
                  prune=False)
        r = res.restarts[0]
        its = r.iterations if hasattr(r, "iterations") else len(r.log)
        secs = r.seconds if hasattr(r, "seconds") else args.budget
        init_loss = getattr(r, "init_loss", float("nan"))
        print(f"| {method} | {its} | {its / max(secs, 1e-9):.1f} | {init_loss:.4g} | {res.loss:.4g} |")


if __name__ == "__main__":
    main()
