"""OpenCL C kernels from an IR program, vectorised across pixels.

PoCL on a CPU does not vectorise scalar code across work-items (see
``docs/platform.md``: scalar trig is ~8x slower than explicit ``float8``), so
the emitted kernels vectorise by hand: each work-item computes ``VW``
horizontally adjacent pixels (``VW`` = 4, 8 or 16: the runtime picks the
device's native float width, ``runtime.opencl.native_vector_width``; the
emitter's default and ``adelta compile``'s is 16) for a band of rows,
looping over the rows.  Every IR value falls in one of three
classes:

``invariant``  reads no pixel coordinate (constants, params, uniforms,
               scales): computed once per work-item, before the row loop,
               as a scalar;
``row``        depends on ``fragCoord.y`` but not on x: a scalar computed
               once per row;
``lane``       depends on x (or on noise / seeds): a ``floatN`` / ``intN``
               vector, one lane per pixel.

Bools are ``int`` masks (-1 true, 0 false) in scalar and vector code alike,
the form OpenCL's vector comparisons produce and ``select`` consumes; ints
are ``int``/``intN``.  Where OpenCL's builtins differ from the reference
semantics of ``adelta.ir.ops`` (integer division by zero, wrapping integer
arithmetic, NaN-propagating ``min``/``max``, ``sign``, ``round``, ``ftoi``
of NaN), small helper functions with numpy's behaviour are emitted, and
PoCL 3.0 vector builtins measured to return wrong values are routed around
(``prelude.pocl_workarounds``), and the cheap ones, which PoCL 3.0 leaves
as out-of-line library calls, are spelled inline (``spelling.vselect``,
``vconvert``, ``LANEWISE_MATH``, the prelude's packed types).  ``FP_CONTRACT`` is off: one IR instruction is one
rounding, as in numpy.

Kernels write each output to its own planar buffer (``out[y*W + x]``,
bottom row first) with unaligned vector stores (the last, partial segment
of a row stores lane by lane), or, with ``reduce=True``, sum each output over the
image into one partial sum per work-group (local-memory reduction; the host
adds the partial sums in float64).

Gradient programs read forward values at neighbouring pixels through
``nb``.  Two strategies compute them:

``recompute``  evaluates the operand again at the neighbour's coordinates
               (x+-1, y+-1) inside the work-item: simple and general (nested
               ``nb`` works), up to 5x the forward work;
``shared``     (default) computes each forward value once per pixel.  The y
               neighbours come from a rolling window of three rows carried
               through the row loop (each row's values are computed once and
               used as the row above, the row itself and the row below).  The
               x neighbours come from the same vector: the work-item's
               segments overlap by one pixel on each side (lanes 0 and VW-1
               are computed but not written), so x+-1 of an output lane is
               the next or previous lane, a swizzle.  This costs 2 of VW
               lanes; a separate 2-lane halo was measured 2x slower (PoCL
               runs ``float2`` trig at the cost of a full vector).  It needs
               every ``nb`` operand to be free of ``nb`` and seeds, and falls
               back to ``recompute`` otherwise.

A gradient program's outputs are ``select(sampled, Aδ, AD)`` (marked
LAZY): only pixels near an edge need the Aδ side, which is 5-20x the
forward program.  Two ways to skip it elsewhere (``LAZY_MODES``):

``split``      (default) two kernels.  The first (``eager``) computes the
               flag, the AD side and the other outputs over the image (the
               AD side, ``select(reaches, AD, 0)`` marked LAZY, inside
               ``if (any(reaches))`` with its sums: vectors of background,
               whose branches reach no parameter, skip it), and
               appends the pixels whose flag is set to a per-work-item list
               (raster order); the runtime compacts the lists in work-item
               order (deterministic, unlike atomics) and the second
               (``edges``: a fixed number of work-items taking the list's
               vectors in turn) computes the Aδ side at the listed pixels, one
               pixel a lane, every neighbour recomputed from the lane's own
               coordinates (``gathered_classes``), and overwrites the AD
               value (or adds its sums to those of the pixels away from
               edges).  It pays for the Aδ side at the edge pixels only:
               3-11% of a corpus image at 512x512 against 18-39% of 16-pixel
               blocks.  The lists hold each pixel as ``y << 16 | x``, with
               a tag beside it naming its list (``abi.EDGE_TAGS``).  Where the
               edge kernel is long (``JUMP_CLASS_MIN_STATEMENTS``) and the
               shader's Boolean decisions fit one word, the pixels around
               which one decision (unit) changes, or none, are tagged with
               that jump class and go to one more kernel, a switch over a
               program per class in which the other decisions keep the
               pixel's value (``transform.jump_classes``: 93% of
               celtic_knot's edge pixels, each at ~1/9 of the edge
               kernel's statements); the runtime lists them class by class.
               Without classes, where the edge kernel is long
               (``AXIS_SPLIT_MIN_STATEMENTS``) the pixels whose jumps lie
               along one axis only (57-64% of them) go to their own lists
               and edge kernels, which differentiate that axis's kernels
               only (``transform.gradient.axis_specialised``: 60-66% of the
               statements).
``block``      one kernel that computes the Aδ side inside
               ``if (any(flag))`` for each 16-pixel block, sharing the
               neighbours' values as above.  The split falls back to it
               where recomputing the neighbours would cost more than the
               edge kernel's own work (``MAX_RECOMPUTED_SHARE``: ray
               marches); benchmarks/bench_backends.py times both.

The package, one idea a module:

``plan``          which kernels exist for a program and the emitter's
                  options, and the programs they print (the only module
                  here that runs program transformations); ``emit_source``;
``abi``           the kernel ABI: ``KernelSource``, every kernel's
                  arguments (the C signatures and the runtime's argument
                  lists both come from ``kernel_arguments``), the edge
                  lists' encoding and tags;
``analysis``      the scheduling analyses (value classes, demanded sites);
``spelling``      how each op is written, the PoCL workarounds' spellings;
``prelude``       the C helper functions the kernels start with, and the
                  runtime's compaction and sum kernels;
``writer``        the kernel writer (whole program, eager, edges);
``class_writer``  the jump classes' kernel (a switch of writer cases).
"""

from adelta.emit.opencl.abi import CLASS_TAG, EDGE_TAGS, KernelSource
from adelta.emit.opencl.analysis import lazy_selects
from adelta.emit.opencl.plan import (AXIS_SPLIT_MIN_STATEMENTS, JUMP_CLASS_MIN_STATEMENTS, LAZY_MODES,
                                     MAX_RECOMPUTED_SHARE, STRATEGIES, VECTOR_WIDTHS, OpenCLEmitter, emit_source)

__all__ = ["AXIS_SPLIT_MIN_STATEMENTS", "CLASS_TAG", "EDGE_TAGS", "JUMP_CLASS_MIN_STATEMENTS", "KernelSource",
           "LAZY_MODES", "MAX_RECOMPUTED_SHARE", "OpenCLEmitter", "STRATEGIES", "VECTOR_WIDTHS", "emit_source",
           "lazy_selects"]
