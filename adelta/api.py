"""The Python API: load a shader, render it, take gradients, export it.

    >>> import adelta
    >>> shader = adelta.load("corpus/disk.adsl")
    >>> image = shader.render((256, 256))                  # HxWx3 float32, top row first
    >>> g = shader.grad((256, 256), "radius")              # HxW d(R+G+B)/d radius
    >>> shader.info()                                      # parameters and Dirac flags

The command line (``adelta.cli``) is a thin layer over this module.  Images
are numpy arrays with the top row first, as files store them; backends
work bottom row first (Shadertoy's ``fragCoord``), and every evaluation
goes through ``Shader.evaluator`` (``adelta.runtime.evaluator``), which
converts between the two (``adelta.runtime.backend.to_image``/``from_image``).

Parameter values may be given as ``None`` (the file's initial values), a
dict in the parameter-file shape (``{"center": [0.5, 0.5]}``), or a flat
vector in declaration order (``shader.layout``).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from adelta.diagnostics import AdeltaError, FileError, OptionError, SourceFile
from adelta.ir.ops import Op
from adelta.ir.program import Program
from adelta.params import (ParamInfo, ParamLayout, checked, count, finite_number, parse_rv_scale,
                           positive_number, seed_value)
from adelta.ir.continuity import Continuity, analyse
from adelta.ir.passes import rebuild
from adelta.runtime.backend import default_backend, get_backend
from adelta.runtime.evaluator import Evaluator
from adelta.sampling import DEFAULT_RV_SCALE

if TYPE_CHECKING:  # imported where used: loading a shader needs neither
    from adelta.transform.gradient import Wrt

GRAD_METHODS = ("adelta", "ad", "fd", "spsa")
DEFAULT_FD_STEP = 1e-3
DEFAULT_SPSA_STEP = 1e-2


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        size = int(w), int(h)
    except ValueError:
        raise AdeltaError(f"bad size '{text}': expected WIDTHxHEIGHT, for example 512x512") from None
    if size[0] <= 0 or size[1] <= 0 or size[0] * size[1] > 64_000_000:
        raise AdeltaError(f"bad size '{text}': width and height must be positive and at most 64 megapixels")
    return size


def as_size(size) -> tuple[int, int]:
    """A (width, height) pair or a 'WxH' string, checked as ``--size`` is."""
    if isinstance(size, str):
        return parse_size(size)
    try:
        w, h = size
        if isinstance(w, bool) or isinstance(h, bool) or int(w) != w or int(h) != h:
            raise ValueError
    except (TypeError, ValueError):
        raise AdeltaError(f"bad size {size!r}: expected (width, height) or 'WxH'") from None
    return parse_size(f"{int(w)}x{int(h)}")


class Frames:
    """``Shader.frames`` of the numpy and OpenCL backends: one evaluator,
    one parameter vector."""

    def __init__(self, evaluator, theta):
        self.evaluator, self.theta = evaluator, theta

    def __enter__(self) -> "Frames":
        return self

    def __exit__(self, *exc) -> None:
        pass

    def render(self) -> np.ndarray:
        return self.evaluator.render(self.theta)


@dataclass
class GradResult:
    grad: np.ndarray  # HxW float32, top row first
    seconds: float


class Shader:
    """A checked and lowered .adsl program."""

    def __init__(self, source: SourceFile, unit, elaborated):
        self.source = source
        self.unit = unit
        self._elab = elaborated
        self.program: Program = elaborated.program
        self.params: list[ParamInfo] = elaborated.params
        self.layout = ParamLayout(self.params)
        info = self.continuity
        for p in self.params:
            off = self.layout.offsets[p.name]
            p.dirac = any(info.is_dirac_component(off + j) for j in range(p.size))
        self._grad_cache: dict = {}
        self.byte_order_mark = False  # the file began with one (kept by fitted.adsl)

    # ------------------------------------------------------------ loading

    @classmethod
    def from_source(cls, text: str, path: str = "<string>", pruned=frozenset()) -> "Shader":
        from adelta.parser import parse
        from adelta.sema.lower import elaborate
        text = text[1:] if text.startswith("\ufeff") else text  # a UTF-8 byte-order mark
        unit = parse(text, path)
        return cls(SourceFile(path, text), unit, elaborate(unit, pruned))

    @classmethod
    def load(cls, path: str, pruned=frozenset(), switchable: bool = False) -> "Shader":
        """The shader of ``path`` without the ``@prunable`` blocks ``pruned``;
        ``switchable``: each other block runs only where its uniform
        ``adelta.sema.lower.PRUNED_UNIFORM + label`` is 0 (what a fit uses to
        drop blocks without new programs)."""
        from adelta.parser import parse_file
        from adelta.sema.lower import elaborate
        unit = parse_file(path)
        text = _read_text(path)
        bom = text.startswith("\ufeff")
        text = text[1:] if bom else text  # spans do not count a byte-order mark
        shader = cls(SourceFile(str(path), text), unit, elaborate(unit, pruned, switchable))
        shader.byte_order_mark = bom
        return shader

    @cached_property
    def continuity(self) -> Continuity:
        return analyse(self.program)

    @property
    def dirac_components(self) -> list[int]:
        return [i for i in range(self.layout.size) if self.continuity.is_dirac_component(i)]

    @property
    def random_variable_components(self) -> list[int]:
        """The components that can get random variables (paper 7.2): the
        Dirac ones, except those a ray march depends on (appendix D.4)."""
        marched = set(self.program.meta.get("raymarch_params", ()))
        return [i for i in self.dirac_components if i not in marched]

    @property
    def prunable(self):
        return self._elab.prunable

    # ------------------------------------------------------------ parameters

    def values(self, params=None) -> np.ndarray:
        if params is None:
            return self.layout.init_vector()
        if isinstance(params, dict):
            vec = self.layout.init_vector()
            for name, value in params.items():
                if name not in self.layout.by_name:
                    raise AdeltaError(f"unknown parameter '{name}'")
                p = self.layout.by_name[name]
                flat = np.asarray(value, dtype=np.float64).ravel()
                if flat.size != p.size:
                    raise AdeltaError(f"parameter '{name}' needs {p.size} values, got {flat.size}")
                off = self.layout.offsets[name]
                vec[off:off + p.size] = flat
            return vec
        vec = np.asarray(params, dtype=np.float64).ravel()
        if vec.size != self.layout.size:
            raise AdeltaError(f"expected {self.layout.size} parameter values, got {vec.size}")
        return vec

    def info(self) -> list[dict]:
        out = []
        for p in self.params:
            out.append({"name": p.name, "type": p.type_name, "init": p.nested(p.init),
                        "range": [p.lo, p.hi] if p.bounded else None,
                        "init_range": list(p.init_range) if p.init_range is not None else None,
                        "dirac": bool(p.dirac)})
        return out

    # ------------------------------------------------------------ evaluation

    @staticmethod
    def uniforms(width: int, height: int, time: float = 0.0) -> dict[str, float]:
        """The Shadertoy uniforms' component values of a render (``adelta.ir.uniforms``)."""
        from adelta.ir.uniforms import values
        return values(width, height, time)

    def evaluator(self, size, backend: str = "numpy", time: float = 0.0, fp64: bool = False,
                  program: Program | None = None) -> Evaluator:
        """The one way to evaluate this shader's programs at ``size`` on
        ``backend`` (numpy or opencl; ImportError where that backend's
        library is missing): renders, gradient maps and totals, with the
        Shadertoy uniforms of this size and ``time``, in fp32 (or
        ``fp64``), pictures top row first (``adelta.runtime.evaluator``).
        ``program``: the forward program ``render`` evaluates (default the
        shader's)."""
        size = as_size(size)
        return Evaluator(get_backend(backend), self.program if program is None else program, size,
                         self.uniforms(size[0], size[1], time), np.float64 if fp64 else np.float32)

    def render(self, size, params=None, backend: str = "numpy", time: float = 0.0,
               fp64: bool = False) -> np.ndarray:
        """The image, HxWx3 float32, top row first.  From the OpenCL backend
        it is a strided view of the planes the kernel wrote (no copy), from
        ``gl`` (the GLSL export on OpenGL, ``adelta.runtime.gl``) a view of
        the rows read back; ``np.ascontiguousarray`` makes an interleaved
        copy."""
        return self.frames(size, params, backend, time, fp64).render()

    def frames(self, size, params=None, backend: str = "numpy", time: float = 0.0,
               fp64: bool = False):
        """Repeated renders of one setting: ``frames.render()`` is
        ``render(...)``'s image, the set-up (parameter vector, uniforms; for
        ``gl`` the export, compile and framebuffer) done once here.  What
        ``render --repeat --timings`` and the benchmarks time; a context
        manager (``gl`` keeps its context current in the block)."""
        size = as_size(size)
        time = checked(finite_number, "time", time)
        if backend == "gl":
            from adelta.runtime.gl import gl_frames
            return gl_frames(self, size, params, time)
        return Frames(self.evaluator(size, backend, time, fp64), self.values(params))

    def gradient_program(self, wrt: list[Wrt], method: str = "adelta", random_vars: bool = False) -> Program:
        key = (tuple(wrt), method, random_vars)
        prog = self._grad_cache.get(key)
        if prog is None:
            from adelta.transform.gradient import gradient_program
            forward = self.forward_program(random_vars)
            prog = gradient_program(forward, wrt, method)
            self._grad_cache[key] = prog
        return prog

    def _unit_seed_program(self, wrt: Wrt, method: str, random_vars: bool) -> Program:
        """The gradient program of d(R+G+B)/d(wrt): the seed leaves replaced
        by the constant 1 (and folded)."""
        key = ("unit seeds", wrt, method, random_vars)
        prog = self._grad_cache.get(key)
        if prog is None:
            def one(b, ins):
                return b.f(1.0) if ins.op is Op.SEED else None
            prog = rebuild(self.gradient_program([wrt], method, random_vars), one)
            prog.meta.pop("remap", None)
            self._grad_cache[key] = prog
        return prog

    def forward_program(self, random_vars: bool = False) -> Program:
        if not random_vars:
            return self.program
        key = ("forward", True)
        prog = self._grad_cache.get(key)
        if prog is None:
            from adelta.transform.gradient import add_random_variables
            prog = add_random_variables(self.program, self.random_variable_components)
            self._grad_cache[key] = prog
        return prog

    def range_widths(self) -> np.ndarray:
        """Each component's range width, 1.0 for an unbounded one: the unit
        of every range-normalised quantity (``--step``, ``--rv-scale``)."""
        lo, hi = self.layout.lo_hi()
        return np.where(np.isnan(hi - lo), 1.0, hi - lo)

    def non_finite_message(self, params, what: str = "render", render=None) -> str:
        """Why every pixel of a render (or gradient) at ``params`` is NaN or
        infinite: the components at an end of their range, outside it or
        at zero are the suspects; with ``render(vec)`` (an image), each is
        moved to its range's middle (or its initial value) in turn, and the
        first whose move gives a finite pixel is named as the cause."""
        vec = self.values(params)
        names = self.layout.component_names
        lo, hi = self.layout.lo_hi()
        init = self.layout.init_vector()

        def where(i):
            v = vec[i]
            if np.isfinite(lo[i]) and v == lo[i]:
                return f"the low end of its range [{lo[i]:g}, {hi[i]:g}]"
            if np.isfinite(hi[i]) and v == hi[i]:
                return f"the high end of its range [{lo[i]:g}, {hi[i]:g}]"
            if np.isfinite(lo[i]) and not lo[i] <= v <= hi[i]:
                return f"outside its range [{lo[i]:g}, {hi[i]:g}]"
            return "zero" if v == 0 else None

        suspects = [i for i in range(vec.size) if where(i) is not None]
        head = f"every pixel of the {what} is NaN or infinite"
        if render is not None:
            for i in suspects[:8]:
                moved = vec.copy()
                moved[i] = (lo[i] + hi[i]) / 2 if np.isfinite(lo[i]) else (init[i] if init[i] != vec[i] else 1.0)
                if moved[i] == vec[i]:
                    continue
                if np.isfinite(np.asarray(render(moved))).any():
                    return (f"{head}: {names[i]} = {vec[i]:g} is {where(i)}, and the shader has no finite "
                            f"value there (with {names[i]} = {moved[i]:g} it renders); choose another value")
        if suspects:
            listed = ", ".join(f"{names[i]} = {vec[i]:g} ({where(i)})" for i in suspects[:6])
            return f"{head} (check the values at the ends of their ranges: {listed})"
        if vec.size == 0:
            return f"{head} (the shader has no parameters: it computes NaN or infinity at every pixel)"
        shown = ", ".join(f"{names[i]} = {vec[i]:g}" for i in range(min(vec.size, 6)))
        return f"{head} with {shown}{', ...' if vec.size > 6 else ''}"

    def default_scales(self, rv_scale: float = DEFAULT_RV_SCALE, overrides=()) -> np.ndarray:
        """Initial random-variable scale of every component, in parameter
        units: ``rv_scale`` times the range width on the Dirac parameters
        (none on those a ray march depends on); ``overrides``, pairs of a
        parameter or component name and its own fraction (``("ring_tilt",
        2.0)``), replace it for those components."""
        width = self.range_widths()
        fraction = np.full(self.layout.size, float(rv_scale))
        for name, value in overrides:
            fraction[list(self.components_of(name, "rv_scale"))] = value
        scales = np.zeros(self.layout.size)
        rv = self.random_variable_components
        scales[rv] = fraction[rv] * width[rv]
        return scales

    def components_of(self, name: str, option: str | None = None) -> tuple[int, ...]:
        """Component indices of a whole parameter (``fill``) or of one
        component (``center.x``, ``r[3]``); AdeltaError naming it otherwise
        (an ``OptionError`` of ``option``, the argument that named it, when given)."""
        name = str(name).strip()
        if name in self.layout.by_name:
            off = self.layout.offsets[name]
            return tuple(range(off, off + self.layout.by_name[name].size))
        try:
            return (self.layout.component(name),)
        except KeyError as exc:
            if option is None:
                raise AdeltaError(exc.args[0]) from None
            raise OptionError(option, f": {exc.args[0]}") from None

    def grad(self, size, param: str, params=None, method: str = "adelta", step: float | None = None,
             backend: str = "numpy", random_vars: bool = False, seed: int = 0, samples: int = 1,
             time: float = 0.0, fp64: bool = False, rv_scale=None,
             seeds: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """Per-pixel d(R+G+B)/d(param component), HxW float32, top row first
        (or d(sum of seed*colour) when ``seeds`` (top row first) is given).

        ``step`` (fd, spsa; default 1e-3 and 1e-2) is range-normalised, as
        in ``fit``: the perturbation of a bounded component is ``step``
        times its range's width, of an unbounded one ``step`` in parameter
        units; the map is the derivative in parameter units either way.
        ``rv_scale`` is a fraction of each Dirac parameter's range, or
        per parameter as ``fit`` takes it (``"0.05,ring_tilt=2"``, a dict);
        None (the default) chooses each scale from the program at these
        values and this size (``adelta.sampling``), as ``fit`` does."""
        from adelta.transform.gradient import Wrt
        if method not in GRAD_METHODS:
            raise AdeltaError(f"unknown method '{method}' (choose {', '.join(GRAD_METHODS)})")
        try:
            comp = self.layout.component(param)
        except KeyError as e:
            raise AdeltaError(str(e.args[0])) from None
        if step is not None:
            step = checked(positive_number, "step", step)
        samples = checked(count, "samples", samples)
        seed = checked(seed_value, "seed", seed)
        time = checked(finite_number, "time", time)
        rv_default, rv_overrides = checked(lambda _, v: parse_rv_scale(v), "rv_scale", rv_scale)
        w, h = size = as_size(size)
        vec = self.values(params)
        ev = self.evaluator(size, backend, time, fp64)
        scales = None
        if random_vars:
            from adelta.sampling import initial_scales
            scales = initial_scales(self, size, vec, rv_default, rv_overrides, backend=backend, time=time)
        if method in ("adelta", "ad"):
            wrt = Wrt(Op.PARAM, comp)
            if seeds is None:  # d(R+G+B): seeds of one folded into the program, nothing to upload
                prog = self._unit_seed_program(wrt, method, random_vars)
            else:
                prog = self.gradient_program([wrt], method, random_vars)
            out = ev.gradient(prog, vec, seeds, [wrt.name], scales=scales, seed=seed, reduce=False)[wrt.name]
            return out.astype(np.float32, copy=False)
        forward = self.forward_program(random_vars)
        weights = None if seeds is None else np.stack([np.asarray(seeds[c]) for c in "rgb"], axis=-1).astype(ev.dtype)

        def colour_sum(v):
            img = ev.render(v, forward, scales=scales, seed=seed, image_dtype=np.float64)
            return np.sum(img, axis=-1) if weights is None else np.sum(img * weights, axis=-1)

        width = self.range_widths()  # steps are range-normalised: parameter units = step * width
        if method == "fd":
            hstep = (DEFAULT_FD_STEP if step is None else step) * width[comp]
            e = np.zeros_like(vec)
            e[comp] = hstep
            g = (colour_sum(vec + e) - colour_sum(vec - e)) / (2 * hstep)
        else:
            hstep = DEFAULT_SPSA_STEP if step is None else step
            rng = np.random.default_rng(seed)
            g = np.zeros((h, w))
            for _ in range(samples):
                delta = rng.choice([-1.0, 1.0], size=vec.size)
                diff = colour_sum(vec + hstep * width * delta) - colour_sum(vec - hstep * width * delta)
                g += diff / (2 * hstep * width[comp]) * delta[comp]
            g /= samples
        return g.astype(np.float32)

    # ------------------------------------------------------------ export

    def emit_ir(self) -> str:
        from adelta.ir.printer import format_program
        header = [f"; {self.source.path}: {len(self.program)} instructions"]
        for p in self.params:
            rng = f" in [{p.lo:g}, {p.hi:g}]" if p.bounded else ""
            off = self.layout.offsets[p.name]
            header.append(f"; param {p.type_name} {p.name} = %param {off}..{off + p.size - 1}{rng}"
                          f"{'  dirac' if p.dirac else ''}")
        return format_program(self.program, self.continuity.notes(self.program), header)


def _read_text(path) -> str:
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise FileError(str(path), f"cannot read file: {e.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise FileError(str(path), "file is not UTF-8 text") from None


def load(path: str) -> Shader:
    return Shader.load(path)


def from_source(text: str, path: str = "<string>") -> Shader:
    return Shader.from_source(text, path)


def timed(fn, repeat: int = 1):
    """Run ``fn`` ``repeat`` times; returns (last result, list of seconds)."""
    times = []
    result = None
    for _ in range(max(1, repeat)):
        t0 = _time.perf_counter()
        result = fn()
        times.append(_time.perf_counter() - t0)
    return result, times
