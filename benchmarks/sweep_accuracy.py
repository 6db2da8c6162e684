"""A small accuracy/cost sweep for docs/accuracy.md: wall time vs final L2
of `adelta fit` on the disk (corpus/disk.adsl vs targets/disk.png) for a
few settings, and a Pareto plot.

    .venv/bin/python benchmarks/sweep_accuracy.py -o out/sweep   # ~1-2 min on 2 cores

Writes OUT/sweep.json, OUT/sweep.md and OUT/pareto.png.  Every setting
runs the same restarts (seed 0) from the same poor start; the kernels are
built once before the timed fits.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from adelta.fit import fit

ROOT = Path(__file__).resolve().parent.parent
POOR = {"center": [0.45, 0.55], "radius": 0.12}

BASE = dict(size="64x64", iters=150, restarts=1, method="adelta", random_vars=True, fp64=False, step=None)
SETTINGS = [
    ("base: 64x64, 150 it, 1 restart, fp32, rv", {}),
    ("32x32", {"size": "32x32"}),
    ("50 iterations", {"iters": 50}),
    ("400 iterations", {"iters": 400}),
    ("fp64", {"fp64": True}),
    ("no random vars", {"random_vars": False}),
    ("3 restarts", {"restarts": 3}),
    ("FD step 1e-2", {"method": "fd", "step": 1e-2}),
    ("FD step 1e-3", {"method": "fd", "step": 1e-3}),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("-o", "--output", default="out/sweep")
    ap.add_argument("--backend", default="opencl")
    args = ap.parse_args()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    # Build every kernel once (PoCL caches it), so that the seconds below
    # measure fitting rather than the first build of a program.
    for fp64, method in sorted({(dict(BASE, **c)["fp64"], dict(BASE, **c)["method"]) for _, c in SETTINGS}):
        fit(str(ROOT / "corpus/disk.adsl"), str(ROOT / "targets/disk.png"), None, size="32x32", iters=1,
            method=method, fp64=fp64, init=POOR, backend=args.backend, jobs=1, seed=0)
    rows = []
    for label, change in SETTINGS:
        opts = dict(BASE, **change)
        t0 = time.perf_counter()
        r = fit(str(ROOT / "corpus/disk.adsl"), str(ROOT / "targets/disk.png"), None, size=opts["size"],
                iters=opts["iters"], restarts=opts["restarts"], method=opts["method"],
                random_vars=opts["random_vars"], fp64=opts["fp64"], step=opts["step"], init=POOR,
                backend=args.backend, jobs=1, seed=0)
        seconds = time.perf_counter() - t0
        # the loss at 64x64 for comparability across fitting sizes
        from adelta.api import Shader
        from adelta.io.images import read_image
        s = Shader.load(str(ROOT / "corpus/disk.adsl"))
        tgt = read_image(str(ROOT / "targets/disk.png"), size=(64, 64))
        l64 = float(np.mean((s.render((64, 64), r.vector, backend=args.backend) - tgt) ** 2))
        rows.append({"setting": label, "seconds": seconds, "loss": r.loss, "loss_64": l64, **opts})
        print(f"{label:45s} {seconds:7.2f} s  L2 {r.loss:.3e}  L2@64 {l64:.3e}", flush=True)
    (out / "sweep.json").write_text(json.dumps(rows, indent=1))
    lines = ["| setting | seconds | final L2 (fit size) | L2 at 64x64 |", "|---|---|---|---|"]
    lines += [f"| {r['setting']} | {r['seconds']:.2f} | {r['loss']:.3e} | {r['loss_64']:.3e} |" for r in rows]
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    pts = sorted(rows, key=lambda r: r["seconds"])
    front, best = [], np.inf
    for r in pts:
        if r["loss_64"] < best:
            best = r["loss_64"]
            front.append(r)
    for r in rows:
        ax.scatter(r["seconds"], r["loss_64"], color="C1" if r in front else "C0")
        ax.annotate(r["setting"].split(":")[0], (r["seconds"], r["loss_64"]), fontsize=7)
    ax.plot([r["seconds"] for r in front], [r["loss_64"] for r in front], "C1--", lw=1)
    ax.set_xscale("log"); ax.set_yscale("log")
    ax.set_xlabel("wall seconds (whole fit)"); ax.set_ylabel("final L2 at 64x64")
    ax.set_title("disk fit from a poor start: cost vs accuracy (Pareto front dashed)")
    fig.tight_layout(); fig.savefig(out / "pareto.png", dpi=100)


if __name__ == "__main__":
    main()
