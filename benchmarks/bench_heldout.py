"""The held-out protocol: fit targets that adelta did not draw.

    python benchmarks/bench_heldout.py -o OUTDIR [--restarts 4] [--size 128]
        [--time-budget 120] [--scenes celtic6,squares,...] [--compare celtic6]

For every scene of ``benchmarks/heldout/make_targets.py`` (targets written
afresh into OUTDIR/targets, deterministically): the true parameters'
L2 (our shader rendered at them, without the blocks the truth prunes, at the fitting size, against the target
read at that size the way ``fit`` reads it), then ``adelta.fit.fit`` with
default options apart from ``restarts``, ``size``, ``time_budget`` (and
``method``: the ``--compare`` scenes are fitted with FD and SPSA too, at
the same budget, to record them beside Aδ).  Per restart: its final L2,
success (L2 within 2x of the true parameters'), the depth orders /
crossings its final parameters render right (``count_orders`` on a render
of the restart's pruned shader at the truth JSON's ``check_size``), and the seconds at which its logged L2 first
came within 2x (from its kernel build; the restarts run in parallel).  A
scene succeeds when one restart both reaches the L2 and gets every order
right.

Writes OUTDIR/heldout.md (a markdown table) and OUTDIR/heldout.json.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
HELDOUT = ROOT / "benchmarks" / "heldout"
sys.path.insert(0, str(ROOT))


def load_make_targets():
    spec = importlib.util.spec_from_file_location("adelta_heldout_targets", HELDOUT / "make_targets.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def true_loss(shader_path, target_path, truth, size):
    """L2 of the shader (without the truth's ``pruned`` blocks) at the true
    parameters against the target, both at size x size."""
    from adelta.api import Shader
    from adelta.fit.loss import l2
    from adelta.io.images import read_image
    shader = Shader.load(str(shader_path), pruned=frozenset(truth.get("pruned", ())))
    target = read_image(str(target_path), size=(size, size))
    return float(l2(shader.render((size, size), truth["params"]), target))


def orders_of(shader_path, vector, truth, mt, pruned=()):
    from adelta.api import Shader
    shader = Shader.load(str(shader_path), pruned=frozenset(pruned))
    n = truth["check_size"]
    return mt.count_orders(shader.render((n, n), vector), truth)


def run_scene(name, mt, out, restarts, size, budget, method):
    from adelta.fit import fit
    _, shader_file = mt.SCENES[name]
    shader = mt.shader_path(shader_file)
    target = out / "targets" / f"{name}.png"
    truth = json.loads((out / "targets" / f"{name}.json").read_text())
    ref = true_loss(shader, target, truth, size)
    t0 = time.perf_counter()
    res = fit(str(shader), str(target), None, size=(size, size), restarts=restarts,
              time_budget=budget, method=method)
    wall = time.perf_counter() - t0
    rows = []
    for r in res.restarts:
        ok_l2 = r.loss <= 2 * ref
        hit = np.nonzero(np.asarray(r.log_loss) <= 2 * ref)[0]
        right, total = orders_of(shader, r.theta, truth, mt, r.pruned)
        rows.append({"restart": r.restart, "loss": float(r.loss), "iterations": int(r.iterations),
                     "l2_success": bool(ok_l2), "orders_right": right, "orders": total,
                     "seconds_to_l2": float(r.log_seconds[hit[0]]) if hit.size else None,
                     "stopped": r.stopped, "pruned": list(r.pruned)})
    good = [x for x in rows if x["l2_success"] and x["orders_right"] == x["orders"]]
    return {"scene": name, "shader": str(shader.relative_to(ROOT)), "method": method,
            "size": size, "restarts": restarts, "time_budget": budget, "true_loss": ref,
            "best_loss": float(min(x["loss"] for x in rows)),
            "best_orders": max(x["orders_right"] for x in rows), "orders": rows[0]["orders"],
            "success": bool(good),
            "seconds_to_success": min((x["seconds_to_l2"] for x in good), default=None),
            "wall_seconds": wall, "per_restart": rows}


def table(results):
    lines = ["| scene | method | true L2 | best L2 | restarts within 2x | best orders right | "
             "success | s to success | wall s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        n2 = sum(x["l2_success"] for x in r["per_restart"])
        s = r["seconds_to_success"]
        lines.append(f"| {r['scene']} | {r['method']} | {r['true_loss']:.2e} | {r['best_loss']:.2e} | "
                     f"{n2}/{r['restarts']} | {r['best_orders']}/{r['orders']} | "
                     f"{'yes' if r['success'] else 'no'} | {'-' if s is None else f'{s:.1f}'} | "
                     f"{r['wall_seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-o", "--output", required=True, help="output directory (created)")
    ap.add_argument("--restarts", type=int, default=4)
    ap.add_argument("--size", type=int, default=128, help="fitting size N (NxN)")
    ap.add_argument("--time-budget", type=float, default=120.0, help="seconds per scene and method")
    ap.add_argument("--compare", default="celtic6",
                    help="scenes also fitted with fd and spsa at the same budget (comma-separated, "
                         "default celtic6; '' for none)")
    mt_names = ",".join(load_make_targets().SCENES)
    ap.add_argument("--scenes", default=mt_names, help=f"comma-separated (default {mt_names})")
    args = ap.parse_args(argv)
    mt = load_make_targets()
    for name in args.scenes.split(",") + [c for c in args.compare.split(",") if c]:
        if name not in mt.SCENES:
            ap.error(f"unknown scene {name!r} (known: {mt_names})")
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    mt.main([str(out / "targets")])
    results = []
    for name in args.scenes.split(","):
        methods = ["adelta"] + (["fd", "spsa"] if name in args.compare.split(",") else [])
        for method in methods:
            r = run_scene(name, mt, out, args.restarts, args.size, args.time_budget, method)
            results.append(r)
            print(table([r]).splitlines()[-1], flush=True)
            (out / "heldout.json").write_text(json.dumps(results, indent=1) + "\n")
            (out / "heldout.md").write_text(table(results))
    print(table(results))


if __name__ == "__main__":
    main()
