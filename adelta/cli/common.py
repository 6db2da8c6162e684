"""What several commands share: loading a shader and its parameter file,
writing text to stdout or a file, ``--repeat``/``--timings``, and the
check that a render or gradient has finite pixels."""

from __future__ import annotations

import json
import os
import sys

from adelta.diagnostics import AdeltaError, FileError

__all__ = ["load_shader", "load_values", "load_inputs", "write_stdout_or_file", "run_timed", "require_finite", "all_finite"]


def load_shader(path):
    from adelta.api import Shader
    if os.path.isdir(path):
        raise FileError(path, "is a directory, not a shader file")
    if not os.path.exists(path):
        raise FileError(path, "no such file")
    return Shader.load(path)


def load_values(shader, params_path):
    from adelta.io.paramfile import load_params
    if params_path is None:
        return shader.layout.init_vector()
    vec, warnings = load_params(params_path, shader.layout)
    for w in warnings:
        print(f"{params_path}: warning: {w}", file=sys.stderr)
    return vec


def load_inputs(args):
    """The shader of ``args.file`` and its values (``args.params``, else the
    file's), once ``args.output`` (where given) is checked not to be an input."""
    shader = load_shader(args.file)
    if args.output:
        from adelta.io.atomic import check_output_path
        check_output_path(args.output, [args.file] + ([args.params] if args.params else []))
    return shader, load_values(shader, args.params)


def write_stdout_or_file(text, out):
    from adelta.io.atomic import atomic_write_text
    if out is None or out == "-":
        sys.stdout.write(text)
    else:
        atomic_write_text(out, text)


def run_timed(fn, args):
    from adelta.api import timed
    result, _ = timed(fn, 1)  # warm-up: kernel build, caches
    times = []
    if args.repeat > 1 or args.timings:
        result, times = timed(fn, max(1, args.repeat))
    if args.timings:
        from statistics import median
        from adelta.io.atomic import atomic_write_text
        payload = {"median_s": median(times), "min_s": min(times), "frames": len(times)}
        atomic_write_text(args.timings, json.dumps(payload) + "\n")
    return result


def all_finite(a) -> bool:
    import numpy as np
    return bool(np.isfinite(a).all())


def require_finite(image, what, render, shader, vec, hint=None):
    """An image (or gradient map) with no finite pixel is an error naming
    the likely cause (``hint`` added); one with some non-finite pixels a
    warning."""
    import numpy as np
    bad = ~np.isfinite(image)
    if image.ndim == 3:
        bad = bad.any(axis=2)
    if not bad.any():
        return
    if bad.all():
        raise AdeltaError(shader.non_finite_message(vec, what, render) + (hint or ""))
    print(f"adelta: warning: {int(bad.sum())} of {bad.size} pixels of the {what} are NaN or infinite",
          file=sys.stderr)
