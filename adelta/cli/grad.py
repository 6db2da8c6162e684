"""``adelta grad FILE --param NAME --size WxH -o OUT``: the per-pixel
gradient map of R+G+B with respect to one parameter component."""

from __future__ import annotations

from adelta.cli.common import all_finite, load_inputs, require_finite, run_timed
from adelta.diagnostics import AdeltaError, FileError

__all__ = ["run"]


def run(args) -> int:
    from adelta.api import parse_size
    from adelta.runtime.backend import default_backend
    size = parse_size(args.size)
    shader, vec = load_inputs(args)
    backend = args.backend or default_backend()
    try:
        shader.layout.component(args.param)
    except KeyError as e:
        raise AdeltaError(f"--param: {e.args[0]}") from None
    g = run_timed(lambda: shader.grad(size, args.param, vec, method=args.method, step=args.step,
                                     backend=backend, random_vars=args.random_vars, seed=args.seed,
                                     samples=args.samples, time=args.time, fp64=args.fp64,
                                     rv_scale=args.rv_scale), args)
    render = lambda v: shader.render(size, v, backend=backend, time=args.time, fp64=args.fp64)  # noqa: E731
    if not all_finite(g):  # a render with no finite pixel is the cause to name first
        require_finite(render(vec), "render", render, shader, vec)
    hint = None
    if args.method in ("fd", "spsa") or args.random_vars:
        hint = (f"; try a smaller --step (now {args.step if args.step is not None else 'the default'})"
                if args.method in ("fd", "spsa") else "") + \
               ("; try a smaller --rv-scale" if args.random_vars else "")
    require_finite(g, f"{args.method} gradient", None, shader, vec, hint)
    _write_grad(args.output, g)
    return 0


def _write_grad(path, g):
    import numpy as np
    from adelta.io.atomic import atomic_path
    low = path.lower()
    if low.endswith(".npy"):
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, g.astype(np.float32))
    elif low.endswith(".png"):
        from adelta.io.images import write_gradient_png
        write_gradient_png(path, g)
    else:
        raise FileError(path, "gradient maps are written as .npy or .png")
