"""One evaluator per setting: what every caller above the backends evaluates through.

    >>> ev = shader.evaluator((64, 64), backend="opencl", fp64=False)
    >>> image = ev.render(theta)                                  # HxWx3, top row first
    >>> totals = ev.gradient(program, theta, seeds, names)        # {name: sum over the image}

``Shader.evaluator`` makes one for a size, a backend, a time and a
precision; ``Shader.render``/``frames``/``grad``, ``adelta.fit.Problem``,
the gradient metric (``adelta.evaluate.metric``), the references
(``adelta.evaluate.reference``) and the random-variable scales
(``adelta.sampling``) all evaluate through it, so the inputs of
a program (``EvalInputs``: parameters, the Shadertoy uniforms, random
variables' scales and noise, seeds) are assembled in one place, and the
row order is converted in one place (``adelta.runtime.backend.to_image``
and ``from_image``): images, seeds and gradient maps here are pictures,
top row first.

A call evaluates the program it is given (``program``; ``render``'s
default is the evaluator's own, the shader's forward program) at the
parameter vector ``theta`` (float64, ``Shader.layout``'s order), with
``scales`` (the random variables' scales, parameter units; None: none),
the noise's ``seed`` and ``iteration``, and ``uniforms``: components set
over the Shadertoy values of this size and time (the fit's pruning
switches, the metric's pixel offset).
"""

from __future__ import annotations

import numpy as np

from adelta.runtime.backend import EvalInputs, from_image, to_image

__all__ = ["Evaluator", "RGB"]

RGB = ("r", "g", "b")


class Evaluator:
    """Evaluations of programs of one shader at one size on one backend."""

    def __init__(self, backend, program, size, uniforms: dict, dtype=np.float32):
        self.backend = backend
        self.program = program
        self.width, self.height = int(size[0]), int(size[1])
        self.uniforms = dict(uniforms)
        self.dtype = np.dtype(dtype)
        self._seeds = None   # the seed planes, allocated once (``input_array``)

    def inputs(self, theta, scales=None, seed: int = 0, iteration: int = 0, uniforms=None,
               seeds=None) -> EvalInputs:
        """The ``EvalInputs`` of one call (``seeds``: backend planes)."""
        return EvalInputs(params=np.asarray(theta, dtype=np.float64),
                          uniforms={**self.uniforms, **uniforms} if uniforms else self.uniforms,
                          scales=None if scales is None else np.asarray(scales, dtype=np.float64),
                          seed=seed, iteration=iteration, seeds=seeds if seeds is not None else {})

    def render(self, theta, program=None, scales=None, seed: int = 0, iteration: int = 0,
               uniforms=None, image_dtype=np.float32) -> np.ndarray:
        """The image, HxWx3 ``image_dtype``, top row first.  Where the
        backend's planes are of that dtype and lie in one block (OpenCL) it
        is a strided view of them (fresh arrays each call); otherwise one
        copy (``to_image``)."""
        program = self.program if program is None else program
        only = None if [n for n, _ in program.outputs] == list(RGB) else list(RGB)
        out = self.backend.evaluate(program, self.width, self.height,
                                    self.inputs(theta, scales, seed, iteration, uniforms),
                                    dtype=self.dtype, outputs=only)
        return to_image([out[c] for c in RGB], image_dtype)

    def seed_planes(self, seeds):
        """``seeds`` (an HxWx3 picture, top row first, or a dict of HxW
        ones per channel) as the backend's planes: written into planes
        allocated once per evaluator as the backend reads them in place."""
        shape = (self.height, self.width)
        given = {c: np.shape(seeds[c]) for c in RGB} if isinstance(seeds, dict) else {"image": np.shape(seeds)}
        for name, got in given.items():
            want = shape if name != "image" else shape + (3,)
            if got != want:
                raise ValueError(f"seed {name!r} has shape {got}, expected {want}")
        if self._seeds is None:
            self._seeds = {c: self.backend.input_array((self.height, self.width), self.dtype) for c in RGB}
        if isinstance(seeds, dict):
            for c in RGB:
                from_image(seeds[c], out=self._seeds[c])
        else:
            from_image(seeds, out=[self._seeds[c] for c in RGB])
        return self._seeds

    def gradient(self, program, theta, seeds, names, scales=None, seed: int = 0, iteration: int = 0,
                 uniforms=None, reduce: bool = True) -> dict:
        """The outputs ``names`` of a gradient program: with ``reduce``, each
        summed over the image (a float); otherwise HxW maps, top row first
        (views, in the evaluator's dtype).  ``seeds``: dL/d(colour), an
        HxWx3 picture or a dict of HxW ones per channel; None for a program
        whose seeds are folded in (``Shader``'s unit-seed programs)."""
        planes = None if seeds is None else self.seed_planes(seeds)
        out = self.backend.evaluate(program, self.width, self.height,
                                    self.inputs(theta, scales, seed, iteration, uniforms, planes),
                                    dtype=self.dtype, reduce=reduce)
        if reduce:
            return {name: out[name] for name in names}
        return {name: to_image(out[name]) for name in names}
