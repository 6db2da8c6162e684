"""What ``fit`` writes into OUTDIR (spec section 3): ``params.json``,
``fitted.adsl``, ``fitted.glsl``, ``render.png``, ``loss.csv``,
``convergence.png``, ``summary.json``, each atomically (``adelta fit``
holds SIGINT/SIGTERM while they are written: ``adelta.cli.signals``); the
CIEDE2000 colour difference of ``summary.json``; reading an earlier fit's
``loss.csv`` to continue it (``--resume``)."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np

from adelta.diagnostics import FileError
from adelta.fit.optimize import RestartResult
from adelta.translate.fitted import fitted_source

__all__ = ["OUTPUT_FILES", "write_outputs", "ciede2000", "loss_csv", "read_loss_csv",
           "with_history", "convergence_figure", "convergence_png", "export_fitted_glsl"]

OUTPUT_FILES = ("params.json", "fitted.adsl", "fitted.glsl", "render.png", "loss.csv",
                "convergence.png", "summary.json")


def export_fitted_glsl(shader, vec, pruned=()) -> str:
    """Shadertoy GLSL of ``shader`` with the values ``vec``, without the
    ``@prunable`` blocks labelled in ``pruned``."""
    from adelta.translate.glsl_export import export_glsl
    return export_glsl(shader, vec, pruned=tuple(pruned))


def ciede2000(render, target) -> dict:
    """Mean and 95th percentile of CIEDE2000 between two sRGB images
    (display values clipped to [0, 1]; sRGB -> XYZ -> L*a*b*, D65)."""
    import warnings
    import matplotlib  # noqa: F401  (before colour: see docs/platform.md)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*related API features are not available.*")
        import colour
    a = np.clip(np.asarray(render, dtype=np.float64), 0.0, 1.0).reshape(-1, 3)
    b = np.clip(np.asarray(target, dtype=np.float64), 0.0, 1.0).reshape(-1, 3)
    lab_a = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(a))
    lab_b = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(b))
    de = np.asarray(colour.delta_E(lab_a, lab_b, method="CIE 2000"), dtype=np.float64)
    return {"mean": float(np.mean(de)), "p95": float(np.percentile(de, 95))}


def loss_csv(results: list[RestartResult]) -> str:
    lines = ["restart,iteration,seconds,loss"]
    for r in results:
        for it, s, loss in zip(r.log_iteration, r.log_seconds, r.log_loss):
            lines.append(f"{r.restart},{int(it)},{float(s):.6f},{float(loss)!r}")
    return "\n".join(lines) + "\n"


def read_loss_csv(path) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """An earlier fit's ``loss.csv``: {restart: (iterations, seconds, losses)}."""
    rows: dict[int, list[tuple[int, float, float]]] = {}
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError as e:
        raise FileError(str(path), f"cannot read the earlier fit's loss history: {e.strerror or e}") from None
    if not lines or lines[0].strip() != "restart,iteration,seconds,loss":
        raise FileError(str(path), "not a loss history (expected the header restart,iteration,seconds,loss)")
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            r, it, sec, loss = line.split(",")
            rows.setdefault(int(r), []).append((int(it), float(sec), float(loss)))
        except ValueError:
            raise FileError(f"{path}:{n}", f"bad loss history row {line!r}") from None
    return {r: tuple(np.array(col) for col in zip(*v)) for r, v in rows.items()}


def with_history(results: list[RestartResult], history) -> list[RestartResult]:
    """The restarts' logs continued from an earlier run's (``--resume``):
    restart k's new rows follow its old ones, iterations and seconds
    counting on from the old last row; the new starting row (the old best,
    evaluated again) is left out.  Restarts only in ``history`` are kept."""
    from dataclasses import replace
    if not history:
        return results
    out, seen = [], set()
    for r in results:
        seen.add(r.restart)
        if r.restart not in history:
            out.append(r)
            continue
        it0, s0, l0 = history[r.restart]
        keep = r.log_iteration > 0
        out.append(replace(r, log_iteration=np.concatenate([it0, r.log_iteration[keep] + it0[-1]]).astype(np.int64),
                           log_seconds=np.concatenate([s0, r.log_seconds[keep] + s0[-1]]),
                           log_loss=np.concatenate([l0, r.log_loss[keep]])))
    for k in sorted(set(history) - seen):
        it0, s0, l0 = history[k]
        out.append(RestartResult(restart=k, theta=np.zeros(0), scales=np.zeros(0), loss=float(np.min(l0)),
                                 init_loss=float(l0[0]), iterations=int(it0[-1]), seconds=float(s0[-1]),
                                 log_iteration=it0.astype(np.int64), log_seconds=s0, log_loss=l0,
                                 stopped="earlier run"))
    return sorted(out, key=lambda r: r.restart)


def _running_min(values: np.ndarray) -> np.ndarray:
    return np.minimum.accumulate(values) if values.size else values


LABELLED_RESTARTS = 10  # more restarts share one legend entry


def convergence_figure(results: list[RestartResult], title: str):
    """The matplotlib Figure of ``convergence.png``: a labelled thin line
    per restart ("restart k"; one "each restart" entry beyond
    ``LABELLED_RESTARTS``) and the median across restarts in bold."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6.4, 4.0), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    curves = []
    many = len(results) > LABELLED_RESTARTS
    for r in results:
        if r.log_loss.size == 0:
            continue
        t = r.log_seconds
        y = _running_min(r.log_loss)
        ok = np.isfinite(y) & (y > 0)
        if ok.any():
            label = ("each restart" if not curves else None) if many else f"restart {r.restart}"
            ax.step(t[ok], y[ok], where="post", linewidth=0.7, alpha=0.6, label=label)
            curves.append((t, y))
    if curves:
        t_end = max(float(t[-1]) for t, _ in curves)
        grid = np.linspace(0.0, t_end, 200) if t_end > 0 else np.array([0.0])
        stack = []
        for t, y in curves:
            idx = np.searchsorted(t, grid, side="right") - 1
            stack.append(np.where(idx >= 0, y[np.clip(idx, 0, None)], np.nan))
        with np.errstate(all="ignore"), contextlib.suppress(Exception):
            import warnings
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(np.array(stack), axis=0)
            ok = np.isfinite(med) & (med > 0)
            if ok.any() and len(curves) > 1:
                ax.plot(grid[ok], med[ok], color="black", linewidth=2.2,
                        label=f"median of {len(curves)} restarts")
        if any(np.any(y > 0) for _, y in curves):
            ax.set_yscale("log")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_xlabel("seconds (kernel builds excluded)")
    ax.set_ylabel("L2 (best so far)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
    fig.tight_layout()
    return fig


def convergence_png(path: Path, results: list[RestartResult], title: str) -> None:
    from adelta.io.atomic import atomic_path
    fig = convergence_figure(results, title)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})


def write_outputs(out: Path, shader, pruned, vec, render_img, results, summary) -> None:
    from adelta.io.atomic import atomic_write_text
    from adelta.io.images import write_image
    from adelta.io.paramfile import save_params
    save_params(out / "params.json", shader.layout, vec)
    write_image(out / "render.png", render_img)
    atomic_write_text(out / "fitted.adsl", fitted_source(shader, vec))
    atomic_write_text(out / "loss.csv", loss_csv(results))
    convergence_png(out / "convergence.png", results,
                     f"{Path(shader.source.path).name}: {summary['method']}, {len(results)} restart(s)")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "fitted.glsl", export_fitted_glsl(shader, vec, pruned))
