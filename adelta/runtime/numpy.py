"""The numpy reference backend: an interpreter of the IR vectorised over pixels
(``NumpyBackend``, the protocol of ``adelta.runtime.backend``).

It is the semantic baseline every faster backend is compared with, so it is
deliberately plain: each instruction is one numpy call from the op table
(``adelta.ir.ops.OPS``), evaluated on whole rows of pixels at once.  Values
are freed after their last use and the image is processed in bands of rows
to bound memory.  Gradient programs (which read neighbour values through
``nb``) are evaluated on a grid with a one-pixel margin so that every image
pixel has both neighbours on each axis.

Arrays are indexed ``[y, x]`` with ``y = 0`` the bottom row (Shadertoy's
convention, as every backend); ``adelta.runtime.backend.to_image`` turns
them into pictures (top row first).
"""

from __future__ import annotations

import numpy as np

from adelta.ir.noise import hash_uniform
from adelta.ir.ops import Op, OPS
from adelta.ir.program import Program, const_attr_value
from adelta.runtime.backend import EvalInputs


def _needs_margin(program: Program) -> bool:
    return any(ins.op is Op.NB for ins in program.instrs)


def _last_uses(program: Program) -> list[int]:
    last = list(range(len(program.instrs)))
    for k, ins in enumerate(program.instrs):
        for a in ins.args:
            last[a] = k
    for _, v in program.outputs:
        last[v] = len(program.instrs)
    return last


def _shift(v: np.ndarray, direction: int) -> np.ndarray:
    """Value at the neighbouring pixel; edges repeat (only margins see them)."""
    if v.ndim == 0:
        return v
    out = np.empty_like(v)
    if direction == 0:      # x+
        out[:, :-1] = v[:, 1:]
        out[:, -1] = v[:, -1]
    elif direction == 1:    # x-
        out[:, 1:] = v[:, :-1]
        out[:, 0] = v[:, 0]
    elif direction == 2:    # y+
        out[:-1] = v[1:]
        out[-1] = v[-1]
    else:                   # y-
        out[1:] = v[:-1]
        out[0] = v[0]
    return out


def evaluate(program: Program, width: int, height: int, inputs: EvalInputs,
             dtype=np.float32, band_pixels: int = 1 << 16,
             outputs: list[str] | None = None) -> dict[str, np.ndarray]:
    """Run ``program`` over a width x height image; returns each output as
    an [height, width] array (bottom row first) of its IR type."""
    wanted = [(n, v) for n, v in program.outputs if outputs is None or n in outputs]
    margin = 1 if _needs_margin(program) else 0
    dtype = np.dtype(dtype)
    types = {"f": dtype, "i": np.dtype(np.int32), "b": np.dtype(np.bool_)}
    result = {n: np.empty((height, width), dtype=types[program.instrs[v].type]) for n, v in wanted}
    rows = max(1, band_pixels // max(1, width + 2 * margin))
    for y0 in range(0, height, rows):
        y1 = min(height, y0 + rows)
        band = _evaluate_band(program, width, y0, y1, margin, inputs, types, wanted)
        for n, arr in band.items():
            result[n][y0:y1] = arr
    return result


def _evaluate_band(program, width, y0, y1, margin, inputs, types, wanted):
    fdt = types["f"]
    px = np.arange(-margin, width + margin)
    py = np.arange(y0 - margin, y1 + margin)
    shape = (len(py), len(px))
    pxg, pyg = np.meshgrid(px, py)
    coord = (pxg.astype(fdt) + fdt.type(0.5), pyg.astype(fdt) + fdt.type(0.5))
    last = _last_uses(program)
    values: list = [None] * len(program.instrs)
    params = np.asarray(inputs.params, dtype=np.float64)
    for k, ins in enumerate(program.instrs):
        op = ins.op
        t = types[ins.type]
        if op is Op.CONST:
            val = np.asarray(const_attr_value(ins), dtype=t)
        elif op is Op.PARAM:
            val = np.asarray(params[ins.attr], dtype=t)
        elif op is Op.COORD:
            val = coord[ins.attr]
        elif op is Op.UNIFORM:
            val = np.asarray(inputs.uniforms.get(ins.attr, 0.0), dtype=t)
        elif op is Op.SCALE:
            scales = inputs.scales
            val = np.asarray(0.0 if scales is None else scales[ins.attr], dtype=t)
        elif op is Op.NOISE:
            val = hash_uniform(inputs.seed, inputs.iteration, ins.attr, pxg, pyg).astype(t)
        elif op is Op.SEED:
            seed = inputs.seeds.get(ins.attr)
            val = np.zeros(shape, dtype=t)
            if seed is not None:
                val[margin:shape[0] - margin, margin:shape[1] - margin] = seed[y0:y1]
        elif op is Op.NB:
            val = _shift(values[ins.args[0]], ins.attr)
        else:
            fn = OPS[op].numpy
            val = fn(*(values[a] for a in ins.args))
            val = np.asarray(val)
            if val.dtype != t:
                val = val.astype(t)
        values[k] = val
        for a in set(ins.args):
            if last[a] == k:
                values[a] = None
    out = {}
    for n, v in wanted:
        arr = np.broadcast_to(values[v], shape)
        out[n] = arr[margin:shape[0] - margin, margin:shape[1] - margin]
    return out


class NumpyBackend:
    """The reference backend (``adelta.runtime.backend.Backend``)."""

    name = "numpy"

    def evaluate(self, program, width, height, inputs, dtype=np.float32, outputs=None, reduce=False):
        out = evaluate(program, width, height, inputs, dtype=dtype, outputs=outputs)
        if reduce:
            return {k: float(np.sum(v, dtype=np.float64)) for k, v in out.items()}
        return out

    @staticmethod
    def input_array(shape, dtype=np.float32) -> np.ndarray:
        """An uninitialised array to pass as an input (a seed plane)."""
        return np.empty(shape, dtype=dtype)
