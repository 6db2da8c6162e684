"""``adelta render FILE --size WxH -o OUT``: an image on the OpenCL, numpy
or GL backend, timed with ``--repeat``/``--timings``."""

from __future__ import annotations

from adelta.cli.common import load_inputs, require_finite, run_timed

__all__ = ["run"]


def run(args) -> int:
    from adelta.api import parse_size
    from adelta.runtime.backend import default_backend
    from adelta.io.images import write_image
    size = parse_size(args.size)
    shader, vec = load_inputs(args)
    backend = args.backend or default_backend()
    # set up once, then the frames alone are timed (what the benchmarks time)
    with shader.frames(size, vec, backend=backend, time=args.time, fp64=args.fp64) as frames:
        img = run_timed(frames.render, args)
    require_finite(img, "render", lambda v: shader.render(size, v, backend="numpy" if backend == "gl" else backend,
                                                           time=args.time, fp64=args.fp64), shader, vec)
    write_image(args.output, img)
    return 0
