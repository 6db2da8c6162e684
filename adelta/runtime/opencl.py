"""Running IR programs as OpenCL kernels on PoCL (the CPU).

``OpenCLRuntime.evaluate`` has exactly the contract of the numpy reference
``adelta.runtime.numpy.evaluate`` (same ``EvalInputs``, same ``{name: [H, W]
array}`` result, bottom row first), plus ``reduce=True`` for the fitting
loop, which only needs each output's sum over the image.

Facts about PoCL this module is built around (``docs/platform.md``):

* PoCL links every kernel with the system ``ld`` at first launch and kills
  the process (SIGABRT, no Python exception) when it is missing, so the
  runtime checks for ``ld`` before it builds anything and says what to
  install;
* the platform is chosen by name ('Portable Computing Language'), since two
  installs (pip's and Debian's) may both be present;
* PoCL's on-disk kernel cache is pointed at ``~/.cache/adelta/pocl`` (unless
  ``POCL_CACHE_DIR`` is already set; a temporary directory where the user
  cache cannot be written) before the platform is first touched;
* before a program's kernels are emitted and built, their size is checked
  against the OpenCL budget and a cold build estimated at 2 s or more is
  announced to ``adelta.runtime.notices``'s listeners; what was built is
  marked in PoCL's cache (``adelta.runtime.kernel_cache``), and ``builds``
  counts the builds;
* programs are built once per (source, options) per runtime and kernels are
  created once with ``cl.Kernel``; a fit evaluates the same program
  thousands of times, so each launch re-sets only the arguments that
  changed, inputs (parameters, seed planes) are read by the kernel in place
  and per-pixel outputs written in place into the arrays ``evaluate``
  returns (``USE_HOST_PTR``: no copy on a CPU device, no copy command to
  wait for), and work buffers (partial sums, a lazy split's pixel lists)
  are reused across calls of the same size;
* PoCL reads a host array in place only at the device's base address
  alignment (128 bytes here) and copies it at every call otherwise: the
  output planes are allocated at that alignment, and a misaligned input
  (numpy aligns to 16 bytes) is copied into an aligned array kept for the
  next call;
* a gradient program split in two parts (``adelta.emit.opencl``, lazy
  mode ``split``) runs as commands with one wait at the end: the first
  kernel, a one-work-item compaction of its per-work-item pixel lists in
  work-item order (``prelude.compact_source``) into one list per edge kernel (the
  jump classes' list class by class, each padded to whole vectors), and
  the edge kernels (all axes; x only; y only; the jump classes), each a
  fixed number of work-items looping over its list (a host read of the
  counts between the kernels left the device idle while the host worked
  out the launch);
* a reduce evaluation's per-work-group partial sums are added on the
  device, in float64 and in group order (``prelude.sum_source``), so that
  one small read ends the call (``input_array`` gives callers inputs the
  kernels read in place).

The runtime holds no C: the kernels, its own included, come from
``adelta.emit.opencl``, and every argument list it passes is the kernel
ABI's (``adelta.emit.opencl.abi``: ``KernelSource.arguments``,
``COMPACT_ARGUMENTS``, ``sum_arguments``), each argument's value chosen by
its role (``abi.bind``).

Build failures become an ``AdeltaError`` pointing at the generated line
and at the ``.adsl`` line behind it.
"""

from __future__ import annotations

import atexit
import functools
import os
import re
import shutil
import tempfile
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from adelta.cache import writable_cache_dir
from adelta.diagnostics import AdeltaError, Diagnostic
from adelta.runtime.backend import EvalInputs
from adelta.emit.opencl import OpenCLEmitter
from adelta.emit.opencl.abi import COMPACT_ARGUMENTS, EDGE_TAGS, MAX_EDGE_LIST_SIDE, KernelSource, bind, \
    sum_arguments
from adelta.emit.opencl.prelude import compact_source, sum_source
from adelta.ir.program import Program
from adelta.runtime.kernel_cache import BuiltMarks, announce, check_kernel_size

PLATFORM_NAME = "Portable Computing Language"
TOOLCHAIN_PACKAGES = "apt-get install binutils libc6-dev libgcc-12-dev"
# Correctly rounded fp32 division and sqrt, as numpy; no warnings about
# generated code (self-comparisons and the like are the program's own).
BUILD_OPTIONS = ("-cl-fp32-correctly-rounded-divide-sqrt", "-w")
_BUILD_MESSAGE = re.compile(r"(?:error|warning)?:?\s*[^\s:]*:(\d+):(\d+):\s*(?:error:\s*)?(.*)")


# ---------------------------------------------------------------- environment

def configure_pocl_cache() -> str:
    """Point PoCL's kernel cache at adelta's cache dir unless the user chose
    one; must run before the platform is first queried.  Where the user
    cache cannot be written, a temporary directory removed at exit (every
    kernel is then built again in each process)."""
    if "POCL_CACHE_DIR" not in os.environ:
        path = writable_cache_dir("pocl")
        if path is None:
            path = Path(tempfile.mkdtemp(prefix="adelta-pocl-"))
            atexit.register(shutil.rmtree, path, True)
        os.environ["POCL_CACHE_DIR"] = str(path)
    return os.environ["POCL_CACHE_DIR"]


def check_linker() -> None:
    """PoCL aborts the process without ``ld``: fail in plain words first."""
    if shutil.which("ld") is None:
        raise AdeltaError(
            "the OpenCL backend needs the system linker 'ld', which is not on PATH: "
            f"PoCL links every kernel with it. Install it with `{TOOLCHAIN_PACKAGES}` "
            "(or run scripts/bootstrap.sh)")


def choose_platform(name: str = PLATFORM_NAME):
    """The OpenCL platform called ``name`` (PoCL by default)."""
    import pyopencl as cl

    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:
        platforms = []
        reason = f" ({exc})"
    else:
        reason = ""
    matching = [p for p in platforms if p.name == name]
    if not matching:
        found = ", ".join(repr(p.name) for p in platforms) or "none"
        raise AdeltaError(
            f"no OpenCL platform named {name!r} (found: {found}){reason}. adelta runs its "
            "kernels on PoCL: install it with `pip install 'pyopencl[pocl]'` "
            f"and the toolchain PoCL links with (`{TOOLCHAIN_PACKAGES}`)")
    return matching[0]


# ---------------------------------------------------------------- build errors

def build_error(source: KernelSource, log: str) -> AdeltaError:
    """An AdeltaError naming the first error of a build log, the generated
    line it points at and the ``.adsl`` line behind that line."""
    first = None
    for raw in log.splitlines():
        match = _BUILD_MESSAGE.search(raw)
        if match and ("error" in raw):
            first = match
            break
    if first is None:
        return AdeltaError(Diagnostic(None, "OpenCL build failed", notes=[log.strip()[-2000:]]))
    line, message = int(first.group(1)), first.group(3).strip()
    span = source.line_spans.get(line)
    notes = [f"generated OpenCL line {line}: {source.source_line(line).strip()}"]
    if span is None:
        notes.append("no .adsl line is recorded for that generated line")
    notes.append("build log:\n" + log.strip()[-2000:])
    return AdeltaError(Diagnostic(span, f"OpenCL build failed: {message}", notes=notes))


# ---------------------------------------------------------------- runtime

@dataclass
class _Compiled:
    source: KernelSource
    kernel: object            # cl.Kernel
    # a lazy split's edge kernels: (source, cl.Kernel) of source.edges, then
    # of source.axis_edges (the pixels whose jumps lie along x only, y only)
    edges: list = field(default_factory=list)
    classes: tuple | None = None   # (source, cl.Kernel) of source.class_edges


@dataclass
class _ProgramEntry:
    """Kernels emitted for one live Program object."""

    ref: weakref.ref
    signature: tuple
    kernels: dict = field(default_factory=dict)


FP64_MAX_WIDTH = 8


def native_vector_width(device) -> int:
    """The kernels' lanes per work-item on ``device``: its native float
    vector width (one SIMD register: 16 with AVX-512, 8 with AVX2), at
    least 4.  Measured on an AVX2 CPU (2026-12-17): float8 kernels ran
    1.5-1.9x faster than float16 ones, render and gradient alike; on an
    AVX-512 CPU float16 was the fastest
    (benchmarks/results/backends-history-2026-12-14-to-17.md)."""
    native = int(getattr(device, "native_vector_width_float", 0) or 0)
    return 16 if native >= 16 else 8 if native >= 8 else 4


class OpenCLRuntime:
    """Builds and runs adelta kernels on one PoCL device."""

    def __init__(self, platform_name: str = PLATFORM_NAME, vector_width: int | None = None,
                 strategy: str = "shared", local_size: tuple[int, int] = (8, 1),
                 rows_per_item: int = 128, lazy: str = "split", axis_split: bool = True,
                 jump_classes: bool = True, profile: bool = False):
        cache_dir = configure_pocl_cache()
        check_linker()
        import pyopencl as cl

        self._cl = cl
        self.platform = choose_platform(platform_name)
        self.device = self.platform.get_devices()[0]
        self.context = cl.Context([self.device])
        # what this device has built into PoCL's cache, by any process (``kernel_cache``)
        self.built = BuiltMarks(cache_dir, f"{self.platform.version}\0{self.device.name}\0"
                                           f"{self.device.driver_version}")
        # with ``profile``, every launch's (kernel name, event) goes to
        # ``trace`` (a list the caller empties), its device times readable
        # (benchmarks/profile_gradient.py)
        properties = cl.command_queue_properties.PROFILING_ENABLE if profile else 0
        self.queue = cl.CommandQueue(self.context, properties=properties)
        self.trace: list | None = [] if profile else None
        if vector_width is None:
            vector_width = native_vector_width(self.device)
            fp64_width = max(4, vector_width // 2)
        else:
            fp64_width = vector_width
        self.vector_width = vector_width
        self.strategy = strategy
        self.local_size = tuple(local_size)
        # rows a work-item loops over (halved on small images, ``_launch_shape``):
        # 128 rather than 32 made the split gradient 7-11% faster at 512x512
        # (fewer partial sums to add, fewer rows computed twice by the rolling
        # window, fewer work-groups), renders unchanged (2026-12-17)
        self.rows_per_item = rows_per_item
        # double16 kernels of long programs (a 64-step ray march) crash PoCL 3.0
        # at run time (segmentation fault); double8 is one AVX-512 register anyway
        self._emitters = {fp64: OpenCLEmitter(fp64, min(fp64_width, FP64_MAX_WIDTH) if fp64 else vector_width,
                                              self.local_size, strategy, lazy, axis_split, jump_classes)
                          for fp64 in (False, True)}
        self._kernels: dict[tuple, object] = {}
        self.builds = 0              # OpenCL programs this runtime built (clBuildProgram)
        self._seen: dict[int, _ProgramEntry] = {}
        self._buffers: dict[tuple, object] = {}
        self._last_args: dict = {}   # kernel -> its arguments at the last launch
        self._last_lists = None      # the last split's list counts (``edge_counts``)
        # PoCL reads a USE_HOST_PTR array in place only at this alignment
        self.alignment = max(64, int(self.device.mem_base_addr_align) // 8)
        self._staging: dict = {}     # input key -> an aligned copy of a misaligned input
        self._persistent: set = set()  # ids of the buffers in self._buffers
        # work-items of a lazy split's edge kernel, each taking every
        # edge_items-th vector of the list: enough groups to balance the
        # device's threads, few partial sums to read
        self.edge_items = 16 * max(1, int(self.device.max_compute_units))

    # ------------------------------------------------------------ building

    @property
    def supports_fp64(self) -> bool:
        return "cl_khr_fp64" in self.device.extensions

    def kernel_source(self, program: Program, fp64: bool = False, reduce: bool = False,
                      outputs: list[str] | None = None) -> KernelSource:
        return self._compiled(program, fp64, outputs, reduce).source

    def build(self, source: KernelSource, options: tuple[str, ...] = BUILD_OPTIONS):
        """The kernel of ``source``, built once per (source, options).  The
        key is the OpenCL C text, as PoCL's on-disk cache's: what leaves the
        text alone (a parameter's value or range) never rebuilds a kernel."""
        key = (source.text, tuple(options))
        kernel = self._kernels.get(key)
        if kernel is None:
            cl = self._cl
            program = cl.Program(self.context, source.text)
            self.builds += 1
            try:
                program.build(options=list(options))
            except cl.RuntimeError as exc:
                raise build_error(source, self._build_log(program, exc)) from None
            kernel = cl.Kernel(program, source.name)
            self._kernels[key] = kernel
            self.built.add(source.text, options)
        return kernel

    def is_cached(self, source: KernelSource, options: tuple[str, ...] = BUILD_OPTIONS) -> bool:
        """Built by this runtime, or in PoCL's cache (``kernel_cache.BuiltMarks``)."""
        return (source.text, tuple(options)) in self._kernels or self.built.has(source.text, options)

    def _build_log(self, program, exc) -> str:
        try:
            log = program.get_build_info(self.device, self._cl.program_build_info.LOG)
        except self._cl.Error:
            log = ""
        return log or str(exc)

    def _compiled(self, program: Program, fp64: bool, outputs, reduce: bool) -> _Compiled:
        entry = self._entry(program)
        key = (fp64, None if outputs is None else tuple(outputs), bool(reduce))
        compiled = entry.kernels.get(key)
        if compiled is None:
            if fp64 and not self.supports_fp64:
                raise AdeltaError(f"the OpenCL device {self.device.name!r} has no fp64 support")
            check_kernel_size(program)
            source = self._emitters[fp64].emit(program, reduce=reduce, outputs=outputs)
            edges = [] if source.edges is None else [source.edges] + list(source.axis_edges)
            kernels = [source] + edges + ([] if source.class_edges is None else [source.class_edges])
            check_kernel_size(program, [k.text for k in kernels])
            announce([k.text for k in kernels if not self.is_cached(k)], len(program.instrs))
            classes = None if source.class_edges is None else (source.class_edges, self.build(source.class_edges))
            compiled = _Compiled(source, self.build(source), [(one, self.build(one)) for one in edges], classes)
            entry.kernels[key] = compiled
        return compiled

    def _entry(self, program: Program) -> _ProgramEntry:
        """The cache entry of a Program object (Programs are mutable and
        unhashable: keyed by identity, checked by a cheap signature)."""
        key = id(program)
        signature = (len(program.instrs), tuple(program.outputs))
        entry = self._seen.get(key)
        if entry is not None and entry.ref() is program and entry.signature == signature:
            return entry
        seen = self._seen

        def forget(ref, key=key):
            if key in seen and seen[key].ref is ref:
                del seen[key]

        entry = _ProgramEntry(weakref.ref(program, forget), signature)
        self._seen[key] = entry
        return entry

    # ------------------------------------------------------------ running

    def evaluate(self, program: Program, width: int, height: int, inputs: EvalInputs,
                 dtype=np.float32, outputs: list[str] | None = None,
                 reduce: bool = False) -> dict:
        """Same semantics as ``adelta.runtime.numpy.evaluate``; with
        ``reduce=True`` returns ``{name: float}``, each output summed over
        the image (in float64 on the host, over per-work-group sums).
        Running out of device or host memory is a plain AdeltaError."""
        try:
            return self._evaluate(program, width, height, inputs, dtype, outputs, reduce)
        except (MemoryError, self._cl.MemoryError) as exc:
            raise AdeltaError(f"out of memory evaluating a {width}x{height} image on the OpenCL "
                              f"device ({exc}); try a smaller image size") from None
        except self._cl.Error as exc:
            code = getattr(getattr(exc, "code", None), "__int__", lambda: None)()
            text = str(exc)
            if "OUT_OF_RESOURCES" in text or "OUT_OF_HOST_MEMORY" in text or \
                    "MEM_OBJECT_ALLOCATION_FAILURE" in text or code in (-4, -5, -6):
                raise AdeltaError(f"the OpenCL device ran out of memory or resources for a "
                                  f"{width}x{height} image ({text.strip()}); try a smaller image size") from None
            raise

    def _evaluate(self, program: Program, width: int, height: int, inputs: EvalInputs,
                  dtype, outputs, reduce) -> dict:
        dtype = np.dtype(dtype)
        if dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise ValueError(f"dtype must be float32 or float64, not {dtype}")
        compiled = self._compiled(program, dtype == np.float64, outputs, reduce)
        source = compiled.source
        if width <= 0 or height <= 0 or not source.outputs:
            return self._empty_result(source, width, height, dtype, reduce)
        launch = self._launch_shape(width, height, source.pixels_per_item, source.local_size)
        if source.records_edges and max(width, height) > MAX_EDGE_LIST_SIDE:
            raise AdeltaError(f"a {width}x{height} gradient is wider or taller than its edge lists index "
                              f"({MAX_EDGE_LIST_SIDE} pixels); try a smaller image size")
        uploaded: dict = {}
        values = self._input_values(source, width, height, inputs, dtype, launch, uploaded)
        recording = self._edge_buffers(source, launch)
        values.update(recording)
        if reduce:
            values["partial"] = self._buffer("partial", launch.groups * len(source.outputs) * dtype.itemsize)
            self._run(compiled.kernel, bind(source.arguments, values), launch)
            if not recording:
                return self._sums([(source, launch.groups, "partial")], dtype)
            # (the edge kernels' arguments are made while the first kernel runs)
            groups = self._run_edges(compiled, width, height, inputs, dtype, launch, uploaded, recording, None)
            return self._sums([(source, launch.groups, "partial"), (source.edges, groups, "edge_partial")], dtype)
        images = self._output_images(source, width, height, dtype)
        values["out"] = _by_name(source, images)
        self._run(compiled.kernel, bind(source.arguments, values), launch)
        if recording:
            self._run_edges(compiled, width, height, inputs, dtype, launch, uploaded, recording, images)
        return self._finish_images(source, images)

    def _edge_buffers(self, source: KernelSource, launch: "_Launch") -> dict:
        """A lazy split's recording buffers, by role: a pixel count per
        work-item and room for each work-item's pixels and their tags."""
        if not source.records_edges:
            return {}
        items, capacity = _edge_list_shape(source, launch)
        return {"edge_count": self._buffer("edge_count", items * 4),
                "edge_pixels": self._buffer("edge_pixels", items * capacity * 4),
                "edge_tags": self._buffer("edge_tags", items * capacity * 4)}

    def _run_edges(self, compiled: _Compiled, width, height, inputs, dtype, launch: "_Launch", uploaded,
                   recording: dict, images) -> int:
        """Enqueue the edge kernels of a lazy split over the pixels the
        first kernel recorded, compacted on the device in work-item order
        into one list per edge kernel (so that results do not depend on
        scheduling, and the host waits once, at the end).  They scatter
        into ``images``, or write per-group sums one after the other into
        buffer ``edge_partial`` (the same outputs): returns their number."""
        source = compiled.source
        items, capacity = _edge_list_shape(source, launch)
        lists = [self._buffer(f"edge_list{j}", items * capacity * 4) for j in range(3)]  # room for every pixel
        totals = [self._buffer(f"edge_total{j}", 4) for j in range(3)]
        vw, n_classes = source.vector_width, source.n_classes
        class_lists = [self._buffer("class_pixels", (items * capacity + n_classes * vw) * 4 if n_classes else 4),
                       self._buffer("class_vectors", (items * capacity // vw + n_classes) * 4 if n_classes else 4),
                       self._buffer("class_total", 4)]
        compact = dict(recording, capacity=np.int32(capacity), items=np.int32(items), n_classes=np.int32(n_classes),
                       all_axes=lists[0], x_only=lists[1], y_only=lists[2],
                       n_all_axes=totals[0], n_x_only=totals[1], n_y_only=totals[2], class_pixels=class_lists[0],
                       class_vectors=class_lists[1], class_total=class_lists[2])
        self._run(self._helper_kernel(compact_source(vw), "adelta_compact"), bind(COMPACT_ARGUMENTS, compact),
                  _Launch(1, (1,), (1,), 1))
        self._last_lists = (totals, class_lists if n_classes else None)
        n_items = self.edge_items
        edge_launch = _Launch(1, (n_items, 1), (1, 1), n_items)
        kernels = [(edges, kernel, {"edge_total": totals[j], "edge_list": lists[j]})
                   for j, (edges, kernel) in enumerate(compiled.edges)]
        if compiled.classes is not None:
            kernels.append(compiled.classes + ({"class_total": class_lists[2], "class_vectors": class_lists[1],
                                                "class_pixels": class_lists[0]},))
        groups = n_items * len(kernels)
        if images is None:
            partial = self._buffer("edge_partial", groups * len(source.edges.outputs) * dtype.itemsize)
            ends = [{"first_group": np.int32(j * n_items), "partial": partial} for j in range(len(kernels))]
        else:
            ends = [{"out": _by_name(source, images)}] * len(kernels)
        for (edges, kernel, listed), end in zip(kernels, ends):
            values = self._input_values(edges, width, height, inputs, dtype, launch, uploaded)
            self._run(kernel, bind(edges.arguments, {**values, **listed, **end}), edge_launch)
        return groups

    def edge_counts(self) -> dict[str, int]:
        """The pixels in each list of the last split gradient evaluated (a
        probe for benchmarks and tests; it waits for the queue): ``all
        axes``, ``x only``, ``y only`` and, with jump classes, ``classes``
        (and ``class vectors``, their padded vectors)."""
        if self._last_lists is None:
            return {}
        totals, class_lists = self._last_lists
        counts = {}
        for name, buf in zip(EDGE_TAGS, totals):
            count = np.zeros(1, np.int32)
            self._cl.enqueue_copy(self.queue, count, buf)
            counts[name] = int(count[0])
        if class_lists is not None:
            vectors = np.zeros(1, np.int32)
            self._cl.enqueue_copy(self.queue, vectors, class_lists[2])
            tags = np.zeros(max(1, int(vectors[0])), np.int32)
            self._cl.enqueue_copy(self.queue, tags, class_lists[1])
            counts["classes"] = int((tags[:vectors[0]] >> 8).sum())
            counts["class vectors"] = int(vectors[0])
        return counts

    def _helper_kernel(self, text: str, name: str):
        """One of the runtime's own kernels (compaction, sums), built once."""
        kernel = self._kernels.get((text, name))
        if kernel is None:
            program = self._cl.Program(self.context, text).build()
            self.builds += 1
            kernel = self._kernels[(text, name)] = self._cl.Kernel(program, name)
        return kernel

    def _run(self, kernel, args: list, launch: "_Launch") -> None:
        """Set the arguments that changed since the kernel's last launch
        (pyopencl takes ~5 us an argument; most of a fit's stay the same)
        and enqueue it."""
        last = self._last_args.get(kernel)
        if last is None or len(last) != len(args):
            kernel.set_args(*args)
        else:
            for j, (old, new) in enumerate(zip(last, args)):
                if old is None or (old is not new and not (isinstance(new, np.generic)
                                                           and type(old) is type(new) and old == new)):
                    kernel.set_arg(j, new)
        # remembered: scalars, and the runtime's own buffers (alive as long as
        # it is, so identity is safe); a per-call buffer (inputs and outputs
        # over host arrays) is set every time and not kept alive here
        persistent = self._persistent_ids()
        self._last_args[kernel] = [a if isinstance(a, np.generic) or id(a) in persistent else None
                                   for a in args]
        event = self._cl.enqueue_nd_range_kernel(self.queue, kernel, launch.global_size, launch.local_size)
        if self.trace is not None:
            self.trace.append((kernel.function_name, event))

    def _persistent_ids(self) -> set:
        if len(self._persistent) != len(self._buffers):
            self._persistent = {id(buf) for buf in self._buffers.values()}
        return self._persistent

    def _launch_shape(self, width: int, height: int, pixels_per_item: int,
                      local_size: tuple[int, int]) -> "_Launch":
        l0, l1 = local_size
        segments = -(-width // pixels_per_item)
        rows = max(1, self.rows_per_item)
        min_items = 16 * l0 * l1
        while rows > 1 and segments * -(-height // rows) < min_items:
            rows //= 2
        bands = -(-height // rows)
        g0, g1 = -(-segments // l0) * l0, -(-bands // l1) * l1
        return _Launch(rows, (g0, g1), (l0, l1), (g0 // l0) * (g1 // l1))

    def _input_values(self, source: KernelSource, width, height, inputs: EvalInputs, dtype, launch,
                      uploaded: dict | None = None) -> dict:
        """The values of the kernel's leading arguments (``abi.leading_arguments``),
        by role; ``uploaded`` (per evaluation) keeps the buffers already
        uploaded for another kernel of the call."""
        real = dtype.type
        uploaded = {} if uploaded is None else uploaded

        def upload(role, values, key=None):
            key = role if key is None else (role, key)
            if key not in uploaded:
                uploaded[key] = self._host_buffer(values(), dtype, key)
            return uploaded[key]

        return {
            "W": np.int32(width), "H": np.int32(height), "rows_per_item": np.int32(launch.rows_per_item),
            "params": upload("params", lambda: _leaf_values(inputs.params, source.n_params, "params"),
                             source.n_params)[1],
            "scales": upload("scales", lambda: _leaf_values(inputs.scales, source.n_scales, "scales"),
                             source.n_scales)[1],
            "seed": np.uint32(inputs.seed & 0xFFFFFFFF), "iteration": np.uint32(inputs.iteration & 0xFFFFFFFF),
            "uniform": lambda name: real(inputs.uniforms.get(name, 0.0)),
            "seed plane": lambda name: upload("seed", lambda: _seed_plane(inputs, name, width, height), name)[1],
        }

    def _host_buffer(self, values: np.ndarray, dtype, key=None) -> tuple:
        """(host array, buffer over it): a read-only input the kernel reads
        in place (``USE_HOST_PTR``: no copy on a CPU device, and no copy
        command to wait for: three seed planes at 512x512 took 0.35-0.45 ms
        to copy, the parameter vectors 40 us each).  PoCL reads a host
        array in place only at the device's base address alignment (128
        bytes; numpy's are 16-byte aligned) and otherwise allocates and
        fills a copy of its own at every call (1.1 ms of olympic_rings10's
        2.7 ms plain AD gradient at 512x512, its three seed planes): an array
        that is not aligned is copied into an aligned one, kept per
        ``key`` and reused.  The caller keeps the pair until the kernels
        that read it have finished."""
        values = np.asarray(values)
        if not values.size:
            values = np.zeros(1, dtype=dtype)
        host = values
        if values.dtype != dtype or not values.flags.c_contiguous or values.ctypes.data % self.alignment:
            # one copy (and conversion) into the kept aligned array
            host = self._staging.get(key)
            if host is None or host.shape != values.shape or host.dtype != dtype:
                host = self._staging[key] = aligned_empty(values.shape, dtype, self.alignment)
            np.copyto(host, values, casting="unsafe")
        flags = self._cl.mem_flags.READ_ONLY | self._cl.mem_flags.USE_HOST_PTR
        return host, self._cl.Buffer(self.context, flags, hostbuf=host)

    def input_array(self, shape, dtype=np.float32) -> np.ndarray:
        """An uninitialised array that ``evaluate`` reads in place as an
        input (a seed plane): at the device's base address alignment, so
        that no copy is made at each call (0.13 ms a 512x512 plane)."""
        return aligned_empty(shape, dtype, self.alignment)

    def _output_images(self, source: KernelSource, width, height, dtype) -> list[tuple]:
        """The arrays evaluate returns, each wrapped as the device buffer the
        kernel writes (``USE_HOST_PTR``: on a CPU device the kernel stores
        straight into them, no copy and no shared state between calls)."""
        cl, images = self._cl, []
        flags = cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR
        # outputs of one host type are planes of one block (so that
        # ``adelta.runtime.backend.to_image`` hands three of them back as one
        # HxWx3 view, no copy), each at the device's base
        # address alignment (PoCL copies a misaligned host array, see
        # ``_host_buffer``)
        planes: dict[np.dtype, list] = {}
        for j, (_, ir_type) in enumerate(source.outputs):
            planes.setdefault(np.dtype(_host_dtype(ir_type, dtype)), []).append(j)
        hosts = [None] * len(source.outputs)
        for host_dtype, members in planes.items():
            per_line = max(1, self.alignment // host_dtype.itemsize)
            stride = -(-(width * height) // per_line) * per_line
            block = aligned_empty((len(members), stride), host_dtype, self.alignment)
            for row, j in enumerate(members):
                hosts[j] = block[row, :width * height].reshape(height, width)
        for host in hosts:
            images.append((host, cl.Buffer(self.context, flags, hostbuf=host)))
        return images

    def _finish_images(self, source: KernelSource, images) -> dict:
        """Map each output buffer once (OpenCL's hand-back of a
        ``USE_HOST_PTR`` buffer to the host) and return the arrays."""
        cl = self._cl
        for host, buf in images:   # non-blocking: one wait for the kernels, below
            mapped, _ = cl.enqueue_map_buffer(self.queue, buf, cl.map_flags.READ, 0,
                                              host.shape, host.dtype, is_blocking=False)
            mapped.base.release(self.queue)
        self.queue.finish()
        return {name: _ir_array(host, ir_type)
                for (name, ir_type), (host, _) in zip(source.outputs, images)}

    def _sums(self, parts: list, dtype) -> dict:
        """Each output's sum over the per-group partial sums of the kernels
        in ``parts`` ((source, groups, buffer role), the first holding every
        output), added in float64 on the device in group order (one small
        read; adding 344 x 80 partial sums on the host after the wait took
        0.1 ms of olympic_rings10's 3.3 ms gradient), or on the host where
        the device has no fp64."""
        columns = [len(source.outputs) for source, _, _ in parts]
        if not self.supports_fp64:
            copies = []
            for source, groups, role in parts:
                partial = np.empty((groups, len(source.outputs)), dtype=dtype)
                self._cl.enqueue_copy(self.queue, partial, self._buffer(role, partial.nbytes), is_blocking=False)
                copies.append(partial)
            self.queue.finish()
            totals = np.concatenate([c.sum(axis=0, dtype=np.float64) for c in copies])
        else:
            tables = [(self._buffer(role, groups * len(source.outputs) * dtype.itemsize),
                       np.int32(groups), np.int32(len(source.outputs))) for source, groups, role in parts]
            if len(tables) == 1:   # the kernel's second table, empty
                tables.append((tables[0][0], np.int32(0), np.int32(0)))
            (a, rows_a, cols_a), (b, rows_b, cols_b) = tables
            out = self._buffer("sums", sum(columns) * 8)
            real = "double" if dtype == np.float64 else "float"
            kernel = self._helper_kernel(sum_source(real), "adelta_sum_columns")
            args = bind(sum_arguments(real), {"a": a, "rows_a": rows_a, "cols_a": cols_a, "b": b, "rows_b": rows_b,
                                              "cols_b": cols_b, "sums": out})
            self._run(kernel, args, _Launch(1, (sum(columns),), (1,), sum(columns)))
            totals = np.empty(sum(columns), dtype=np.float64)
            self._cl.enqueue_copy(self.queue, totals, out)
        sums: dict = {}
        start = 0
        for (source, _, _), n in zip(parts, columns):
            for (name, _), value in zip(source.outputs, totals[start:start + n].tolist()):
                sums[name] = sums.get(name, 0.0) + value
            start += n
        return sums


    @staticmethod
    def _empty_result(source, width, height, dtype, reduce) -> dict:
        if reduce:
            return {name: 0.0 for name, _ in source.outputs}
        shape = (max(0, height), max(0, width))
        return {name: _ir_array(np.zeros(shape, _host_dtype(t, dtype)), t) for name, t in source.outputs}

    # ------------------------------------------------------------ buffers

    def _buffer(self, role: str, nbytes: int):
        """A device buffer for ``role``, reused while the size stays the same."""
        nbytes = max(16, int(nbytes))
        key = (role, nbytes)
        buf = self._buffers.get(key)
        if buf is None:
            buf = self._cl.Buffer(self.context, self._cl.mem_flags.READ_WRITE, nbytes)
            self._buffers[key] = buf
        return buf

    def _upload(self, role: str, host: np.ndarray, dtype):
        host = np.ascontiguousarray(host, dtype=dtype)
        buf = self._buffer(role, host.nbytes)
        if host.size:
            self._cl.enqueue_copy(self.queue, buf, host)
        return buf


def aligned_empty(shape, dtype, alignment: int) -> np.ndarray:
    """An uninitialised C-contiguous array whose data starts at a multiple
    of ``alignment`` bytes."""
    dtype = np.dtype(dtype)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    raw = np.empty(nbytes + alignment, dtype=np.uint8)
    start = (-raw.ctypes.data) % alignment
    return raw[start:start + nbytes].view(dtype).reshape(shape)


@dataclass(frozen=True)
class _Launch:
    rows_per_item: int
    global_size: tuple[int, int]
    local_size: tuple[int, int]
    groups: int


def _edge_list_shape(source: KernelSource, launch: _Launch) -> tuple[int, int]:
    """(work-items, room for pixels per work-item) of a lazy split's lists."""
    return launch.global_size[0] * launch.global_size[1], source.pixels_per_item * launch.rows_per_item


def _by_name(source: KernelSource, images) -> dict:
    """The output buffers by output name (the role ``out`` of the ABI)."""
    return {name: buf for (name, _), (_, buf) in zip(source.outputs, images)}.__getitem__


def _host_dtype(ir_type: str, dtype) -> np.dtype:
    return {"f": np.dtype(dtype), "i": np.dtype(np.int32), "b": np.dtype(np.uint8)}[ir_type]


def _ir_array(host: np.ndarray, ir_type: str) -> np.ndarray:
    """Bool outputs travel as 0/1 bytes; numpy gives them as bool arrays."""
    return host.view(np.bool_) if ir_type == "b" else host


def _leaf_values(values, count: int, what: str) -> np.ndarray:
    if count == 0:
        return np.zeros(1)
    if values is None:
        if what == "scales":
            return np.zeros(count)      # numpy: no scales = all zero
        raise ValueError(f"the program reads {count} {what} but none were given")
    values = np.asarray(values, dtype=np.float64).ravel()
    if values.size < count:
        raise ValueError(f"the program reads {count} {what} but only {values.size} were given")
    return values[:count]


def _seed_plane(inputs: EvalInputs, name: str, width: int, height: int) -> np.ndarray:
    seed = inputs.seeds.get(name)
    if seed is None:
        return np.zeros((height, width))
    seed = np.asarray(seed)
    if seed.shape != (height, width):
        raise ValueError(f"seed {name!r} has shape {seed.shape}, expected {(height, width)}")
    return seed


@functools.lru_cache(maxsize=None)
def shared_runtime() -> OpenCLRuntime:
    """One runtime per process, for callers that do not manage their own."""
    return OpenCLRuntime()
