"""Gradient quality and fits of the TensorFlow-logo scenes (issue 8).

For the ray-marched (``corpus/raymarch/tf_logo_march.adsl``) and the
ray-cast (``corpus/tf_logo_cast.adsl``) scene, at 96x96 on OpenCL:

* per parameter component, the correlation and the relative L1 error of
  the Aδ gradient map (3x3 box-blurred) against an 8x8-supersampled central
  difference (step 2e-2) of the ray-cast scene, also blurred: the
  independent reference (the analytic scene renders what the marched one
  approximates);
* fits to ``targets/tf_logo.png`` at 160x160 from the file's values with
  the Dirac parameters perturbed by ``--perturb`` (a fraction of each
  range, normal, one seed per row), ``--iters`` iterations budget: start
  and final L2, and the L2 of the hand-set values (the scene's floor).

    .venv/bin/python benchmarks/bench_tf_logo.py [--seeds 1,2] [--iters 1500] [--perturb 0.02]

Prints markdown tables (with the date and the machine).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time

import numpy as np

from adelta.api import Shader
from adelta.evaluate.reference import box3, supersampled_difference
from adelta.fit.command import fit
from adelta.io.images import read_image

MARCH = "corpus/raymarch/tf_logo_march.adsl"
CAST = "corpus/tf_logo_cast.adsl"
TARGET = "targets/tf_logo.png"
COMPONENTS = ("s1.x", "s0.z", "s2.y", "c1.x", "c0.y", "c3.x", "view.x", "view.y")


def gradient_table(size=(96, 96)) -> list[str]:
    cast = Shader.load(CAST)
    shaders = {"march": Shader.load(MARCH), "cast": cast}
    rows = ["| component | FD sum | march: corr | march: rel. L1 | march sum | cast: corr | cast: rel. L1 | cast sum |",
            "|---|--:|--:|--:|--:|--:|--:|--:|"]
    for comp in COMPONENTS:
        fd = box3(supersampled_difference(cast, comp, size))
        cells = [comp, f"{fd.sum():.1f}"]
        for name in ("march", "cast"):
            g = box3(shaders[name].grad(size, comp, backend="opencl").astype(np.float64))
            corr = np.corrcoef(fd.ravel(), g.ravel())[0, 1]
            err = np.abs(g - fd).sum() / np.abs(fd).sum()
            cells += [f"{corr:.2f}", f"{err:.2f}", f"{g.sum():.1f}"]
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def fit_table(seeds, iters, perturb, size=(160, 160)) -> list[str]:
    target = read_image(TARGET, size=size).astype(np.float64)
    rows = ["| scene | seed | hand-set L2 | start L2 | final L2 | iterations | stopped | seconds |",
            "|---|--:|--:|--:|--:|--:|---|--:|"]
    for path in (MARCH, CAST):
        s = Shader.load(path)
        floor = float(np.mean((s.render(size, backend="opencl").astype(np.float64) - target) ** 2))
        lo, hi = s.layout.lo_hi()
        width = np.where(np.isnan(hi - lo), 1.0, hi - lo)
        for seed in seeds:
            v = s.values().copy()
            rng = np.random.default_rng(seed)
            dirac = list(s.dirac_components)
            v[dirac] += perturb * rng.standard_normal(len(dirac)) * width[dirac]
            t = time.monotonic()
            r = fit(path, TARGET, None, size=size, iters=iters, init=v)
            res = r.restarts[0]
            rows.append(f"| {path.split('/')[-1]} | {seed} | {floor:.2e} | {res.init_loss:.2e} | {r.loss:.2e} | "
                        f"{res.iterations} | {res.stopped} | {time.monotonic() - t:.0f} |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="1,2,3,4")
    ap.add_argument("--iters", type=int, default=1500)
    ap.add_argument("--perturb", type=float, default=0.02)
    ap.add_argument("--no-fit", action="store_true")
    args = ap.parse_args()
    print(f"# bench_tf_logo: {datetime.date.today().isoformat()}, {platform.processor() or platform.machine()}")
    print()
    print("Gradient maps at 96x96 against a supersampled finite difference of the ray-cast scene:")
    print()
    print("\n".join(gradient_table()))
    if not args.no_fit:
        print()
        print(f"Fits at 160x160 from a {args.perturb:g} perturbation of the Dirac parameters, "
              f"{args.iters}-iteration budget:")
        print()
        print("\n".join(fit_table([int(x) for x in args.seeds.split(",")], args.iters, args.perturb)))


if __name__ == "__main__":
    main()
