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
(``_pocl_workarounds``), and the cheap ones, which PoCL 3.0 leaves as
out-of-line library calls, are spelled inline (``vselect``, ``vconvert``,
``LANEWISE_MATH``, ``_packed_types``).  ``FP_CONTRACT`` is off: one IR instruction is one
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
               a tag beside it naming its list (``EDGE_TAGS``).  Where the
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
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adelta.diagnostics import Span
from adelta.emit.clike import CLikeEmitter, SourceWriter, SpellContext
from adelta.ir.noise import OPENCL_SOURCE as NOISE_SOURCE
from adelta.ir.ops import LEAVES, NEIGHBOURS, NEIGHBOUR_NAMES, Op
from adelta.ir.passes import FORWARD_VALUES, live_values
from adelta.ir.program import LAZY, Program, const_attr_value
from adelta.transform.gradient import axis_flags, axis_specialised
from adelta.transform.jump_classes import MAX_UNITS, changed_units, class_program, jump_units

INVARIANT, ROW, LANE, COLUMN = 0, 1, 2, 3
# the tag a lazy split's first kernel records beside each pixel: the list
# (edge kernel) it goes to, all axes / x only / y only; with jump classes,
# the word of the units that change around it instead, from which the
# compaction lists the pixel under CLASS_TAG + its class (the index of the
# one unit that changes; the number of units: none) or all axes
EDGE_TAGS = {"all axes": 0, "x only": 1, "y only": 2}
CLASS_TAG = 3
CENTRE = (0, 0)
VECTOR_WIDTHS = (4, 8, 16)
STRATEGIES = ("shared", "recompute")
LAZY_MODES = ("split", "block")
# The split's edge kernel recomputes the neighbours' values: when that is
# more than its own work (a ray march's loop at four more sites: 2.2-2.8x
# in the corpus, and a kernel LLVM takes minutes to build), the gradient
# uses lazy blocks instead.  2D corpus shaders: 0.15-0.35.
MAX_RECOMPUTED_SHARE = 1.0
# Edge kernels per axis (``KernelSource.axis_edges``): a pixel whose jumps
# lie along one axis only (57-64% of the corpus's edge pixels) needs that
# axis's kernels only, 60-66% of the edge kernel's statements; each extra
# kernel costs ~0.05 ms a call (launch, its tail) and a build, which pays
# where the edge kernel is long: measured at 512x512, -6% (olympic_rings10,
# 4225 statements) to -11% (celtic_knot) of the gradient; on olympic_rings
# (2080 statements) -3%..+2%, star +3%, disk 0% (2026-12-17).
AXIS_SPLIT_MIN_STATEMENTS = 3000
# Jump classes (``adelta.transform.jump_classes``): where the edge kernel
# is this long, the pixels around which a single unit (or none) changes,
# 93% of celtic_knot's at 512x512, go to one kernel holding a program
# specialised to each unit (celtic_knot: 460-670 values against 4938); the
# others keep the edge kernel (one: its per-axis kernels would not pay).
JUMP_CLASS_MIN_STATEMENTS = 3000
_SWIZZLE = "0123456789abcdef"


# ---------------------------------------------------------------- the result

@dataclass
class KernelSource:
    """A generated kernel and everything the runtime needs to launch it."""

    text: str
    name: str
    kind: str                       # 'forward' or 'gradient'
    reduce: bool
    fp64: bool
    vector_width: int               # lanes per work-item
    pixels_per_item: int            # output pixels per work-item along x
    local_size: tuple[int, int]
    strategy: str                   # how nb values are computed
    n_params: int
    n_scales: int
    uniforms: list[str]             # kernel argument order
    seeds: list[str]
    outputs: list[tuple[str, str]]  # (name, IR type), kernel argument order
    line_spans: dict[int, Span] = field(default_factory=dict)
    # the lazy split (``LAZY_MODES``): this kernel records the pixels that
    # sample a jump (``records_edges``) and ``edges`` computes their Aδ
    # gradient over the compacted list
    records_edges: bool = False
    edges: "KernelSource | None" = None
    # where the lazy flag keeps the axes apart, the edge kernels of the
    # pixels whose jumps lie along x only and along y only (their programs
    # ``axis_specialised``), each over its own list (``EDGE_TAGS``)
    axis_edges: list = field(default_factory=list)
    # the kernel of the pixels sorted into jump classes (``n_classes`` of
    # them), a program per class, or None
    class_edges: "KernelSource | None" = None
    n_classes: int = 0

    def source_line(self, line: int) -> str:
        lines = self.text.splitlines()
        return lines[line - 1] if 1 <= line <= len(lines) else ""


# ---------------------------------------------------------------- analysis

def value_classes(program: Program) -> list[int]:
    """INVARIANT, ROW or LANE for every value (see the module docstring):
    a value that depends on x is a vector, whatever else it depends on."""
    return [LANE if c == COLUMN else c for c in gathered_classes(program)]


def gathered_classes(program: Program) -> list[int]:
    """The edge kernel's classes, where every lane is its own pixel:
    INVARIANT, ROW (y only), COLUMN (x only) or LANE (both); all but
    invariants are vectors, and a value is computed once per distinct
    offset along the axes it depends on."""
    x_of = {INVARIANT: False, ROW: False, COLUMN: True, LANE: True}
    y_of = {INVARIANT: False, ROW: True, COLUMN: False, LANE: True}
    classes: list[int] = []
    for ins in program.instrs:
        if ins.op is Op.COORD:
            c = COLUMN if ins.attr == 0 else ROW
        elif ins.op in (Op.NOISE, Op.SEED):
            c = LANE
        elif ins.op in LEAVES:
            c = INVARIANT
        else:
            x = any(x_of[classes[a]] for a in ins.args)
            y = any(y_of[classes[a]] for a in ins.args)
            c = LANE if x and y else COLUMN if x else ROW if y else INVARIANT
        classes.append(c)
    return classes


def place_of(value_class: int, site):
    """Where a value of this class must be computed for a pixel offset
    ``site`` = (dx, dy): invariants once (None), row values per row only
    (column values, in the edge kernel, per column offset only)."""
    if value_class == INVARIANT or site is None:
        return None
    if value_class == ROW:
        return (0, site[1])
    if value_class == COLUMN:
        return (site[0], 0)
    return site


def _shifted(site, direction: int):
    if site is None:
        return None
    axis, step = NEIGHBOURS[direction]
    return (site[0] + step, site[1]) if axis == 0 else (site[0], site[1] + step)


def operand_site(ins, site, splice_x: bool):
    """The offset at which an instruction at ``site`` reads its operands:
    shifted for ``nb``, except x neighbours spliced from the same vector."""
    if ins.op is not Op.NB or (splice_x and NEIGHBOURS[ins.attr][0] == 0):
        return site
    return _shifted(site, ins.attr)


def demanded_sites(program: Program, roots: list[int], classes: list[int],
                   splice_x: bool = False) -> list[set]:
    """For every value, the pixel offsets at which the roots need it."""
    need: list[set] = [set() for _ in program.instrs]
    for v in roots:
        need[v].add(place_of(classes[v], CENTRE))
    for k in range(len(program.instrs) - 1, -1, -1):
        ins = program.instrs[k]
        for site in need[k]:
            target = operand_site(ins, site, splice_x)
            for a in ins.args:
                need[a].add(place_of(classes[a], target))
    return need


def sharing_possible(program: Program) -> bool:
    """The shared strategy needs nb operands free of nb and seeds."""
    tainted: list[bool] = []
    for ins in program.instrs:
        if ins.op is Op.NB and tainted[ins.args[0]]:
            return False
        tainted.append(ins.op in (Op.NB, Op.SEED) or any(tainted[a] for a in ins.args))
    return True


def lazy_selects(program: Program, wanted) -> tuple[int | None, list[int]]:
    """(flag, outputs) of the outputs ``select(flag, Aδ, AD)`` marked LAZY
    (the gradient transform's choice), when they share one flag."""
    outs = list(dict.fromkeys(v for _, v in wanted
                              if program.instrs[v].op is Op.SELECT and program.instrs[v].attr == LAZY))
    flags = {program.instrs[v].args[0] for v in outs}
    if len(flags) != 1:
        return None, []
    return flags.pop(), outs


# ---------------------------------------------------------------- spellings

# PoCL 3.0 (pocl-binary-distribution, LLVM 14) links its kernel library
# without inlining it: each vector ``select``, ``fabs``, ``sqrt``, ``floor``,
# ``convert_*``, ``vloadN``/``vstoreN`` and ``any`` is an out-of-line call
# that passes its vectors through the stack (olympic_rings10's render kernel
# made 117 ``select``, 30 ``sqrt`` and 30 ``fabs`` calls per row vector).
# The kernels spell these with what clang compiles inline instead: the
# vector ``?:`` (each mask lane's most significant bit picks, as in
# ``select``), ``__builtin_convertvector``, lane-wise ``__builtin_*`` math
# (``LANEWISE_MATH``, vectorised back by LLVM's SLP pass) and packed-struct
# loads and stores (``_memory_helpers``).  The heavy functions (sin, exp,
# atan2, pow, ...) stay library calls: their call costs little beside them.

def vselect(mask: str, if_true: str, if_false: str) -> str:
    """``select(if_false, if_true, mask)`` for vectors, inline."""
    return f"(({mask}) ? ({if_true}) : ({if_false}))"


def vconvert(value: str, type_name: str) -> str:
    """``convert_<type_name>(value)`` (non-saturating), inline; a cast for
    scalar types."""
    if not type_name[-1].isdigit():
        return f"(({type_name})({value}))"
    return f"__builtin_convertvector({value}, {type_name})"


# Lane-wise math helpers (name: arity): exact (IEEE) operations that LLVM
# turns into one vector instruction.
LANEWISE_MATH = {"sqrt": 1, "fabs": 1, "floor": 1, "ceil": 1, "trunc": 1, "copysign": 2}


def _lanewise(name: str):
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        if ctx.width == 1:
            return f"{em.builtin(name)}({', '.join(args)})"
        return f"adelta_{name}{ctx.width}({', '.join(args)})"
    return spell


def _compare(symbol: str):
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        expr = f"{args[0]} {symbol} {args[1]}"
        if ctx.width == 1:
            return f"(-({expr}))"                       # 1/0 -> -1/0 mask
        if ctx.operands[0] == "f" and em.fp64:
            return vconvert(f"({expr})", f"int{ctx.width}")   # double compares give long masks
        return f"({expr})"
    return spell


def _select(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
    if ctx.width == 1:
        return f"({args[0]} ? {args[1]} : {args[2]})"
    mask = args[0]
    if ctx.result == "f" and em.fp64:
        mask = vconvert(mask, f"long{ctx.width}")
    return vselect(mask, args[1], args[2])


def _to_float(masked: bool):
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        x = f"{args[0]} & 1" if masked else args[0]
        if ctx.width == 1:
            return f"(({ctx.fields['float']})({x}))"
        return vconvert(f"({x})", ctx.fields['float'])
    return spell


def _round(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
    """Half away from zero, as the reference (not OpenCL's rint)."""
    def call(name, *operands):
        return _lanewise(name)(em, list(operands), ctx)
    return call("copysign", call("floor", f"({call('fabs', args[0])} + {ctx.fields['half']})"), args[0])


def _wrapping(symbol: str) -> str:
    return "as_int{n}(as_uint{n}({0}) " + symbol + " as_uint{n}({1}))"


def _guarded_trig(name: str):
    """PoCL 3.0's float vector sin/cos/tan: see ``_pocl_workarounds``."""
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        if ctx.width > 1 and not em.fp64:
            return f"adelta_{name}{ctx.width}({args[0]})"
        return f"{name}({args[0]})"
    return spell


def _guarded_pow(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
    """PoCL 3.0's double8/double16 pow: see ``_pocl_workarounds``."""
    if ctx.width >= 8 and em.fp64:
        return f"adelta_pow{ctx.width}({args[0]}, {args[1]})"
    return f"pow({args[0]}, {args[1]})"


class OpenCLEmitter(CLikeEmitter):
    """OpenCL C kernels (``emit``) for forward and gradient programs."""

    BACKEND = "opencl"
    TYPE_MAP = {"f": "float", "i": "int", "b": "int"}   # bools are int masks
    FLOAT_SUFFIX = "f"
    TRUE, FALSE = "(-1)", "0"

    OP_SPELLING = {
        **CLikeEmitter.OP_SPELLING,
        Op.ADD: {"f": "({0} + {1})", "i": _wrapping("+")},
        Op.SUB: {"f": "({0} - {1})", "i": _wrapping("-")},
        Op.MUL: {"f": "({0} * {1})", "i": _wrapping("*")},
        Op.DIV: {"f": "({0} / {1})", "i": "adelta_idiv{n}({0}, {1})"},
        Op.NEG: {"f": "(-{0})", "i": "as_int{n}(-as_uint{n}({0}))"},
        Op.ABS: {"f": _lanewise("fabs"), "i": "as_int{n}(abs({0}))"},
        Op.MIN: {"f": "adelta_fmin{n}({0}, {1})", "i": "(({0} < {1}) ? {0} : {1})"},
        Op.MAX: {"f": "adelta_fmax{n}({0}, {1})", "i": "(({0} > {1}) ? {0} : {1})"},
        Op.SQRT: _lanewise("sqrt"),
        Op.RSQRT: lambda em, args, ctx: f"({ctx.fields['one']} / {_lanewise('sqrt')(em, args, ctx)})",
        Op.FLOOR: _lanewise("floor"),
        Op.CEIL: _lanewise("ceil"),
        Op.TRUNC: _lanewise("trunc"),
        Op.SIN: _guarded_trig("sin"),
        Op.COS: _guarded_trig("cos"),
        Op.TAN: _guarded_trig("tan"),
        Op.POW: _guarded_pow,
        Op.ROUND: _round,
        Op.SIGN: {"f": "adelta_fsign{n}({0})", "i": "adelta_isign{n}({0})"},
        Op.FTOI: "adelta_ftoi{n}({0})",
        Op.LT: _compare("<"),
        Op.LE: _compare("<="),
        Op.GT: _compare(">"),
        Op.GE: _compare(">="),
        Op.EQ: _compare("=="),
        Op.NE: _compare("!="),
        Op.AND: "({0} & {1})",
        Op.OR: "({0} | {1})",
        Op.XOR: "({0} ^ {1})",
        Op.NOT: "(~{0})",
        Op.SELECT: _select,
        Op.ITOF: _to_float(masked=False),
        Op.BTOF: _to_float(masked=True),
        Op.BTOI: "({0} & 1)",
        Op.IMOD: "adelta_imod{n}({0}, {1})",
        Op.SHL: "as_int{n}(as_uint{n}({0}) << as_uint{n}({1} & 31))",
        Op.SHR: "({0} >> ({1} & 31))",
    }
    # Ops the kernel writer handles itself rather than through a spelling.
    LEAF_OPS = frozenset(LEAVES)
    STRUCTURAL_OPS = frozenset({Op.NB})

    def __init__(self, fp64: bool = False, vector_width: int = 16,
                 local_size: tuple[int, int] = (8, 1), strategy: str = "shared",
                 lazy: str = "split", axis_split: bool = True, jump_classes: bool = True):
        super().__init__(fp64)
        if vector_width not in VECTOR_WIDTHS:
            raise ValueError(f"vector width must be one of {VECTOR_WIDTHS}, not {vector_width}")
        if strategy not in STRATEGIES:
            raise ValueError(f"nb strategy must be one of {STRATEGIES}, not {strategy!r}")
        if lazy not in LAZY_MODES:
            raise ValueError(f"lazy mode must be one of {LAZY_MODES}, not {lazy!r}")
        self.vector_width = vector_width
        self.local_size = tuple(local_size)
        self.strategy = strategy
        self.lazy = lazy
        self.axis_split = axis_split   # the split's edge kernels per axis (``KernelSource.axis_edges``)
        self.jump_classes = jump_classes   # the split's kernel by jump class (``KernelSource.class_edges``)
        self.class_min_statements = JUMP_CLASS_MIN_STATEMENTS

    @classmethod
    def handled_ops(cls) -> frozenset[Op]:
        return cls.spelled_ops() | cls.LEAF_OPS | cls.STRUCTURAL_OPS

    # ------------------------------------------------------------ literals

    def nan_literal(self) -> str:
        return "NAN" if not self.fp64 else "(double)NAN"

    def inf_literal(self, negative: bool) -> str:
        inf = "INFINITY" if not self.fp64 else "(double)INFINITY"
        return f"(-{inf})" if negative else inf

    def builtin(self, name: str) -> str:
        """The clang builtin of a scalar math function of this kernel's reals."""
        return f"__builtin_{name}" + ("" if self.fp64 else "f")

    def mask_type(self, width: int) -> str:
        """The mask type ``select`` needs for float vectors of this width."""
        return ("long" if self.fp64 else "int") + ("" if width == 1 else str(width))

    # ------------------------------------------------------------ entry point

    def emit(self, program: Program, kind: str | None = None, reduce: bool = False,
             outputs: list[str] | None = None) -> KernelSource:
        """Kernel source for ``program``; ``kind`` is 'forward' or 'gradient'
        (default: 'gradient' when the program reads seeds or neighbours)."""
        has_gradient_ops = any(ins.op in (Op.NB, Op.SEED) for ins in program.instrs)
        if kind is None:
            kind = "gradient" if has_gradient_ops else "forward"
        if kind not in ("forward", "gradient"):
            raise ValueError(f"kernel kind must be 'forward' or 'gradient', not {kind!r}")
        if kind == "forward" and has_gradient_ops:
            raise ValueError("a program that reads seeds or nb needs a gradient kernel")
        wanted = [(n, v) for n, v in program.outputs if outputs is None or n in outputs]
        if self.lazy == "split" and lazy_selects(program, wanted)[0] is not None:
            edges = _KernelWriter(self, program, kind, reduce, wanted, part="edges")
            if edges.recomputed_share() <= MAX_RECOMPUTED_SHARE:
                edge_source = edges.write()
                units, class_edges = self._class_edges(program, kind, reduce, edges, edge_source)
                # (with classes, the general kernel has few pixels left: one is enough)
                axis_edges = [] if class_edges is not None else \
                    self._axis_edges(program, kind, reduce, wanted, edges, edge_source)
                eager, word = (program, None) if class_edges is None else changed_units(program)
                source = _KernelWriter(self, eager, kind, reduce, wanted, part="eager", tag_axes=bool(axis_edges),
                                       jump_word=word, n_units=len(units)).write()
                source.edges, source.axis_edges = edge_source, axis_edges
                if class_edges is not None:
                    source.class_edges, source.n_classes = class_edges, len(units) + 1
                return source
        return _KernelWriter(self, program, kind, reduce, wanted).write()

    def _class_edges(self, program: Program, kind: str, reduce: bool, edges: "_KernelWriter",
                     edge_source: KernelSource) -> tuple[list[int], "KernelSource | None"]:
        """(units, the kernel of the pixels sorted into their jump classes)
        where the edge kernel is long enough (``JUMP_CLASS_MIN_STATEMENTS``)
        and the program has 2 to ``MAX_UNITS`` units (``class_min_statements``
        and 1 unit where a test asks); ([], None) otherwise."""
        if not self.jump_classes or edges.statements() < self.class_min_statements or \
                FORWARD_VALUES not in program.meta:
            return [], None
        units = jump_units(program)
        if not (2 if self.class_min_statements else 1) <= len(units) <= MAX_UNITS:
            return [], None
        programs = [class_program(program, units, (u,)) for u in units] + [class_program(program, units, ())]
        source = _ClassKernelWriter(self, programs, kind, reduce, [n for n, _ in edge_source.outputs]).write()
        if source.outputs != edge_source.outputs:
            return [], None
        return units, source

    def _axis_edges(self, program: Program, kind: str, reduce: bool, wanted, edges: "_KernelWriter",
                    edge_source: KernelSource) -> list[KernelSource]:
        """The edge kernels of the pixels whose jumps lie along x only and y
        only (``AXIS_SPLIT_MIN_STATEMENTS``), or [] where the split does not
        pay or the flag does not keep the axes apart."""
        if not self.axis_split or edges.statements() < AXIS_SPLIT_MIN_STATEMENTS or \
                axis_flags(program, lazy_selects(program, wanted)[0]) is None:
            return []
        names = {n for n, _ in wanted}
        out = []
        for axis in "xy":
            one = axis_specialised(program, axis)
            out.append(_KernelWriter(self, one, kind, reduce, [(n, v) for n, v in one.outputs if n in names],
                                     part="edges").write())
        # (their sums go beside the first edge kernel's: the same outputs)
        return out if all(one.outputs == edge_source.outputs for one in out) else []


def emit_source(program: Program, kind: str | None = None, *, fp64: bool = False,
                vector_width: int = 16, reduce: bool = False, strategy: str = "shared",
                lazy: str = "split") -> str:
    """Readable OpenCL C for ``program`` (``adelta compile --emit opencl``):
    a split gradient's two kernels one after the other (two programs)."""
    emitter = OpenCLEmitter(fp64=fp64, vector_width=vector_width, strategy=strategy, lazy=lazy)
    source = emitter.emit(program, kind, reduce=reduce)
    if source.edges is None:
        return source.text
    rule = "// " + "-" * 74
    out = (f"{source.text}\n{rule}\n// The second kernel (its own OpenCL program): the Aδ gradient of the\n"
           f"// pixels the first recorded.\n{rule}\n{source.edges.text}")
    for axis, one in zip("xy", source.axis_edges):
        out += (f"\n{rule}\n// The same for the pixels whose jumps lie along {axis} only: that "
                f"axis's kernels.\n{rule}\n{one.text}")
    if source.class_edges is not None:
        out += (f"\n{rule}\n// The pixels around which one unit of the shader's decisions changes, or\n"
                f"// none: a program per jump class, the others' decisions pinned.\n{rule}\n"
                f"{source.class_edges.text}")
    return out


# ---------------------------------------------------------------- helpers

def _helper_source(fp64: bool, vw: int, margin: int, part: str = "whole") -> str:
    """Helper functions with the reference semantics, scalar and vector."""
    parts = ["#pragma OPENCL EXTENSION cl_khr_fp64 : enable"] if fp64 else []
    parts += ["#pragma OPENCL FP_CONTRACT OFF", NOISE_SOURCE.strip("\n")]
    real = "double" if fp64 else "float"
    parts += [_scalar_helpers(real), _vector_helpers(real, vw, fp64),
              _pocl_workarounds(real, vw, fp64), _memory_helpers(real, vw, margin)]
    if part == "eager":
        parts.append(_record_helper(vw, margin))
    elif part == "edges":
        parts.append(_gather_helpers(real, vw))
    return "\n".join(parts) + "\n"


def _scalar_helpers(real: str) -> str:
    return f"""
inline int adelta_idiv(int a, int b) {{        /* x/0 = 0; INT_MIN/-1 wraps */
    if (b == 0) return 0;
    if (a == INT_MIN && b == -1) return a;
    return a / b;
}}
inline int adelta_imod(int a, int b) {{        /* a - trunc(a/b)*b; x%0 = x */
    return as_int(as_uint(a) - as_uint(adelta_idiv(a, b)) * as_uint(b));
}}
inline int adelta_isign(int x) {{ return (x > 0) - (x < 0); }}
inline {real} adelta_fsign({real} x) {{          /* numpy: sign(-0) = +0, sign(nan) = nan */
    return x > 0 ? 1 : (x < 0 ? -1 : (x == 0 ? 0 : x));
}}
inline {real} adelta_fmin({real} a, {real} b) {{ return (a < b || a != a) ? a : b; }}
inline {real} adelta_fmax({real} a, {real} b) {{ return (a > b || a != a) ? a : b; }}
inline int adelta_ftoi({real} x) {{ return x != x ? 0 : convert_int_sat_rtz(x); }}"""


def _vector_helpers(real: str, w: int, fp64: bool) -> str:
    f, i, u = f"{real}{w}", f"int{w}", f"uint{w}"
    nan_mask = vconvert("(x != x)", f"int{w}") if fp64 else "(x != x)"
    suffix = "" if fp64 else "f"
    lanewise = []
    for name, arity in LANEWISE_MATH.items():
        operands = "xy"[:arity]
        lanes = ", ".join(f"__builtin_{name}{suffix}({', '.join(f'{a}.s{_SWIZZLE[l]}' for a in operands)})"
                          for l in range(w))
        lanewise.append(f"inline {f} adelta_{name}{w}({', '.join(f'{f} {a}' for a in operands)}) "
                        f"{{\n    return ({f})({lanes});\n}}")
    return "\n" + "\n".join(lanewise) + f"""
inline int adelta_any{w}({i} m) {{ {_any_body(w)} }}
inline {i} adelta_idiv{w}({i} a, {i} b) {{
    const {i} by_zero = b == 0;
    const {i} wraps = (a == INT_MIN) & (b == -1);
    const {i} q = a / {vselect("by_zero | wraps", f"({i})(1)", "b")};
    return {vselect("by_zero", f"({i})(0)", "q")};
}}
inline {i} adelta_imod{w}({i} a, {i} b) {{
    return as_int{w}(as_uint{w}(a) - as_uint{w}(adelta_idiv{w}(a, b)) * as_uint{w}(b));
}}
inline {i} adelta_isign{w}({i} x) {{ return (x < 0) - (x > 0); }}
inline {f} adelta_fsign{w}({f} x) {{
    {f} r = {vselect("x == 0", f"({f})(0)", "x")};
    r = {vselect("x < 0", f"({f})(-1)", "r")};
    return {vselect("x > 0", f"({f})(1)", "r")};
}}
inline {f} adelta_fmin{w}({f} a, {f} b) {{ return {vselect("(a < b) | (a != a)", "a", "b")}; }}
inline {f} adelta_fmax{w}({f} a, {f} b) {{ return {vselect("(a > b) | (a != a)", "a", "b")}; }}
inline {i} adelta_ftoi{w}({f} x) {{
    return {vselect(nan_mask, f"({i})(0)", f"convert_int{w}_sat_rtz(x)")};
}}
inline {u} adelta_pcg{w}({u} v) {{
    const {u} state = v * 747796405u + 2891336453u;
    const {u} word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}}
inline float{w} adelta_noise{w}(uint seed, uint iteration, uint component, {i} px, {i} py) {{
    const uint h0 = adelta_pcg(seed ^ adelta_pcg(iteration + component * 0x9E3779B9u));
    const {u} pixel = adelta_pcg{w}(as_uint{w}(px) + adelta_pcg{w}(as_uint{w}(py)));  /* shared by components */
    const {u} h = adelta_pcg{w}(pixel + h0);
    return {vconvert("(h >> 8u)", f"float{w}")} * (1.0f / 16777216.0f) - 0.5f;
}}"""


def _any_body(w: int) -> str:
    """``adelta_any``'s body: the halves ORed together until one lane is
    left, log2(w) steps.  An OR of the w lanes one by one compiled to ~20
    shuffles and ORs for int8 (PoCL 3.0, AVX2); the halves cost the first
    kernel of a split gradient 8-15% less on celtic_knot and tf_logo_cast
    (one test per vector for the edge list, 2026-12-17)."""
    steps, vector, n = [], "m", w
    while n > 1:
        n //= 2
        steps.append(f"const {'int' if n == 1 else f'int{n}'} m{n} = {vector}.lo | {vector}.hi;")
        vector = f"m{n}"
    return " ".join(steps) + f" return {vector} < 0;"


def _pocl_workarounds(real: str, w: int, fp64: bool) -> str:
    """Vector builtins of PoCL 3.0 (pocl-binary-distribution, LLVM 14) that
    return wrong values, measured on this project's CPU (AVX-512):

    * float2..float16 sin/cos/tan: when one lane holds |x| >= 2**23 or an
      infinity, the *other* lanes come out wrong (sin(0.001f) = 0.008f).
      Such vectors are evaluated lane by lane (the scalar builtins are
      right); the check costs one compare per call.
    * double8/double16 pow: about 1 lane in 25 is wrong in vectors that mix
      ordinary and special values (pow(1e5, 7) = 0.15).  double4 is right,
      so wide vectors are split into double4 pieces.
    """
    f = f"{real}{w}"
    out = []
    if not fp64:
        for name in ("sin", "cos", "tan"):
            out.append(f"""
inline {f} adelta_{name}{w}({f} x) {{
    if (!adelta_any{w}(adelta_fabs{w}(x) >= 0x1p23f)) return {name}(x);
    {real} t[{w}];
    vstore{w}(x, 0, t);
    for (int l = 0; l < {w}; ++l) t[l] = {name}(t[l]);
    return vload{w}(0, t);
}}""")
    elif w >= 8:
        quarters = [f"x.{_half_path(q, w)}" for q in range(w // 4)]
        pieces = ", ".join(f"pow({q}, {q.replace('x.', 'y.', 1)})" for q in quarters)
        out.append(f"""
inline {f} adelta_pow{w}({f} x, {f} y) {{
    return ({f})({pieces});
}}""")
    return "\n".join(out)


def _half_path(quarter: int, w: int) -> str:
    """The swizzle path (``lo.hi``...) to 4-lane piece ``quarter`` of a vector."""
    parts, size = [], w
    while size > 4:
        size //= 2
        parts.append("hi" if (quarter * 4) % (2 * size) >= size else "lo")
    return ".".join(parts)


def _chunks(first: int, count: int) -> list[tuple[int, int]]:
    """(lane, size) pieces of power-of-two sizes covering lanes first.."""
    out, lane = [], first
    for size in (16, 8, 4, 2, 1):
        while count >= size:
            out.append((lane, size))
            lane += size
            count -= size
    return out


def _lanes(first: int, size: int) -> str:
    return "s" + "".join(_SWIZZLE[first + j] for j in range(size))


def _packed_types(real: str, w: int) -> str:
    """Structs of one vector with byte alignment: loads and stores through
    them are unaligned vector moves, inline (``vloadN``/``vstoreN`` are
    library calls in PoCL 3.0)."""
    sizes = [n for n in (2, 4, 8, 16) if n <= w]
    return "\n".join(f"typedef struct __attribute__((packed)) {{ {elem}{n} v; }} adelta_packed_{elem}{n};"
                     for elem in (real, "int", "uchar") for n in sizes)


def _load(elem: str, size: int, pointer: str) -> str:
    if size == 1:
        return f"({pointer})[0]"
    return f"((__global const adelta_packed_{elem}{size}*)({pointer}))->v"


def _store(elem: str, size: int, pointer: str, value: str) -> str:
    if size == 1:
        return f"({pointer})[0] = {value};"
    return f"((__global adelta_packed_{elem}{size}*)({pointer}))->v = {value};"


def _memory_helpers(real: str, w: int, margin: int) -> str:
    """Loads and stores of a row segment's output lanes (lanes margin ..
    w - 1 - margin), stopping at the image's right edge."""
    n = w - 2 * margin
    out = [_packed_types(real, w)]
    for elem in (real, "int", "uchar"):
        full = "\n".join("        " + _store(elem, size, f"p + {lane - margin}",
                                              f"v.{_lanes(lane, size)}" if size > 1 else f"v.s{_SWIZZLE[lane]}")
                         for lane, size in _chunks(margin, n))
        partial = "\n".join(f"    if (lanes > {lane - margin}) p[{lane - margin}] = v.s{_SWIZZLE[lane]};"
                            for lane in range(margin, w - margin))
        out.append(f"""
inline void adelta_store_{elem}{w}({elem}{w} v, int lanes, __global {elem}* p) {{
    if (lanes >= {n}) {{
{full}
        return;
    }}
{partial}
}}""")
    zero = "0.0" if real == "double" else "0.0f"
    pieces = [zero] * margin + [_load(real, size, f"p + {lane - margin}") for lane, size in _chunks(margin, n)]
    pieces += [zero] * margin
    partial = ", ".join(zero if not margin <= lane < w - margin else
                        f"(lanes > {lane - margin} ? p[{lane - margin}] : {zero})" for lane in range(w))
    out.append(f"""
inline {real}{w} adelta_load_{real}{w}(int lanes, __global const {real}* p) {{
    if (lanes >= {n}) return ({real}{w})({", ".join(pieces)});
    return ({real}{w})({partial});
}}
inline {real} adelta_hsum{w}({real}{w} v) {{
{_hsum_body(real, w)}
}}""")
    return "\n".join(out)


def _record_helper(w: int, margin: int) -> str:
    """Appends the output lanes whose flag is set to a pixel list, and
    their tags to the list beside it."""
    lanes = "\n".join(f"    if (lanes > {lane - margin} && flag.s{_SWIZZLE[lane]}) "
                      f"{{ list[n] = first + {lane - margin}; tags[n++] = tag.s{_SWIZZLE[lane]}; }}"
                      for lane in range(margin, w - margin))
    return f"""
inline int adelta_record{w}(int{w} flag, int{w} tag, int lanes, int first, __global int* list,
                           __global int* tags, int n) {{
{lanes}
    return n;
}}"""


def _gather_helpers(real: str, w: int) -> str:
    """The edge kernel's loads and stores at listed pixels."""
    clamped = ", ".join(f"list[i0 + ({l} < lanes ? {l} : lanes - 1)]" for l in range(w))
    gathered = ", ".join(f"p[pixel.s{_SWIZZLE[l]}]" for l in range(w))
    scatter = "\n".join(f"    if (lanes > {l}) p[pixel.s{_SWIZZLE[l]}] = v.s{_SWIZZLE[l]};" for l in range(w))
    return f"""
inline int{w} adelta_load_index{w}(__global const int* list, int i0, int lanes) {{
    if (lanes >= {w}) return {_load("int", w, "list + i0")};
    return (int{w})({clamped});
}}
inline {real}{w} adelta_gather_{real}{w}(__global const {real}* p, int{w} pixel) {{
    return ({real}{w})({gathered});
}}
inline void adelta_scatter_{real}{w}({real}{w} v, int lanes, int{w} pixel, __global {real}* p) {{
{scatter}
}}"""


def _hsum_body(real: str, w: int) -> str:
    lines, name, width = [], "v", w
    while width > 1:
        width //= 2
        t = real if width == 1 else f"{real}{width}"
        lines.append(f"    const {t} s{width} = {name}.lo + {name}.hi;")
        name = f"s{width}"
    lines.append(f"    return {name};")
    return "\n".join(lines)


def _splice(type_name: str, parts: list[tuple[str, list[int]]]) -> str:
    """A vector literal from lanes of named vectors, e.g.
    ``(float8)(v.s1234, v.s567, v.s7)``."""
    pieces = []
    for name, lanes in parts:
        for start in range(0, len(lanes), 4):
            chunk = lanes[start:start + 4]
            pieces.append(f"{name}.s{''.join(_SWIZZLE[l] for l in chunk)}")
    return f"({type_name})({', '.join(pieces)})"


# ---------------------------------------------------------------- the writer

@dataclass
class _Place:
    """Where a block of values is computed: the pixel offset the values'
    names refer to and the pixel index expressions there."""

    site: tuple[int, int] | None
    px: str          # int vector: pixel x index of each lane
    py: str          # int: pixel y index of the row


class _KernelWriter:
    """Writes one kernel; holds the analysis of the program it prints.

    ``part`` is ``whole`` (the program's outputs), or one of the two
    kernels of a lazy split: ``eager`` (the AD side of the lazy outputs
    and the other outputs, and the list of pixels whose flag is set) and
    ``edges`` (the Aδ side of the lazy outputs at those pixels, one pixel
    a lane, gathered from the list), or ``class`` (a jump class's program,
    whose outputs are that Aδ side, gathered likewise: one case of
    ``_ClassKernelWriter``'s kernel, its names prefixed with ``prefix``).
    An eager kernel given ``jump_word`` (``jump_classes.changed_units``,
    over ``n_units`` units) tags its pixels with that word (the
    compaction sorts them into jump classes by it)."""

    def __init__(self, emitter: "OpenCLEmitter", program: Program, kind: str, reduce: bool,
                 wanted: list[tuple[str, int]], part: str = "whole", tag_axes: bool = False,
                 jump_word: int | None = None, n_units: int = 0, prefix: str = ""):
        self.em = emitter
        self.tag_axes = tag_axes   # (eager) record each pixel's axes for the per-axis edge lists
        self.jump_word, self.n_units = jump_word, n_units
        self.prefix = prefix
        self.program = program
        self.kind = kind
        self.reduce = reduce
        self.part = part
        self.gathered = part in ("edges", "class")
        self.vw = emitter.vector_width
        self.real = "double" if emitter.fp64 else "float"
        # the edge kernel's lanes lie anywhere: everything but invariants is a vector
        self.classes = gathered_classes(program) if self.gathered else value_classes(program)
        self.split_flag, self.masked = None, set()
        if part == "class":
            for name, v in wanted:
                if program.instrs[v].type != "f":
                    raise ValueError(f"class output {name!r} is not a float")
        elif part != "whole":
            flag, outs = lazy_selects(program, wanted)
            if flag is None:
                raise ValueError("a lazy split needs outputs select(flag, Aδ, AD) marked LAZY")
            if self.gathered:   # the Aδ side of the lazy outputs only
                wanted = [(name, program.instrs[v].args[1]) for name, v in wanted if v in outs]
                for name, v in wanted:
                    if program.instrs[v].type != "f":
                        raise ValueError(f"lazy output {name!r} is not a float")
            else:               # the AD side, and the flag that lists the edge pixels
                self.split_flag = flag
                self.masked = {name for name, v in wanted if v in outs} if reduce else set()
                wanted = [(name, program.instrs[v].args[2] if v in outs else v) for name, v in wanted]
        self.wanted = wanted
        roots = [v for _, v in wanted] + ([self.split_flag] if self.split_flag is not None else []) + \
            ([jump_word] if jump_word is not None else [])
        self.strategy = "recompute" if self.gathered else emitter.strategy
        if self.strategy == "shared" and not sharing_possible(program):
            self.strategy = "recompute"
        self.shared = self.strategy == "shared"
        self.need = demanded_sites(program, roots, self.classes, splice_x=self.shared)
        self._check_seeds()
        self.margin = 1 if self.shared and self._splices_x() else 0
        self.rolling = {k for k, sites in enumerate(self.need) if sites & {(0, 1), (0, -1)}}
        self.carried_previous, self.carried_current = self._carried_values()
        self.lazy_flag, self.lazy_outputs, self.lazy = self._lazy_split()
        # PoCL runs a work-group's work-items in lock step through a branch
        # (a group of 8 takes the Aδ side if any one of them needs it, which
        # lost most of the lazy blocks' gain): kernels with lazy blocks, and
        # the edge kernel, whose lanes all take it, run one work-item per group
        self.local_size = (1, 1) if self.lazy_outputs or self.gathered else tuple(emitter.local_size)
        used = [ins for k, ins in enumerate(program.instrs) if self.need[k]]
        self.uniforms = sorted({ins.attr for ins in used if ins.op is Op.UNIFORM})
        self.seeds = sorted({ins.attr for ins in used if ins.op is Op.SEED})
        self.w = SourceWriter()

    # ------------------------------------------------------------ analysis

    def statements(self) -> int:
        """Values computed per pixel (vector statements, invariants aside)."""
        return sum(1 for _, site in self.emitted() if site is not None)

    def recomputed_share(self) -> float:
        """Values computed at a neighbouring offset per value computed at
        the pixel itself."""
        sites = [site for _, site in self.emitted() if site is not None]
        centre = sum(1 for site in sites if site == CENTRE)
        return (len(sites) - centre) / max(1, centre)

    def _check_seeds(self) -> None:
        for k, ins in enumerate(self.program.instrs):
            if ins.op is Op.SEED and self.need[k] - {CENTRE}:
                raise self.em.unsupported(self.program, k, "is read at a neighbouring pixel "
                                          "(nb of a seed-dependent value)")

    def _splices_x(self) -> bool:
        return any(ins.op is Op.NB and NEIGHBOURS[ins.attr][0] == 0 and self.need[k]
                   and self.classes[ins.args[0]] == LANE
                   for k, ins in enumerate(self.program.instrs))

    def emitted(self) -> list[tuple[int, tuple | None]]:
        """(value, offset) of every declaration, in emission order per block."""
        out = [(k, None) for k, sites in enumerate(self.need) if None in sites]
        for k, sites in enumerate(self.need):
            if self.shared:
                if k in self.rolling:
                    out.append((k, (0, 1)))
                elif CENTRE in sites:
                    out.append((k, CENTRE))
            else:
                out.extend((k, s) for s in sorted(s for s in sites if s is not None))
        return out

    def _carried_values(self) -> tuple[set[int], set[int]]:
        """Rolling values read at row y - 1 (kept in ``p_``) and at row y
        (kept in ``c_``); the others are only read at row y + 1."""
        if not self.shared:
            return set(), set()
        previous, current = set(), set()
        for k, site in self.emitted():
            if site != CENTRE:
                continue
            ins = self.program.instrs[k]
            target = operand_site(ins, site, splice_x=True)
            for a in ins.args:
                place = place_of(self.classes[a], target)
                if place == (0, -1):
                    previous.add(a)
                elif place == CENTRE:
                    current.add(a)
        current.update(v for _, v in self.wanted)
        if self.split_flag is not None:
            current.add(self.split_flag)
        previous &= self.rolling
        return previous, (current & self.rolling) | previous

    def _lazy_split(self) -> tuple[int | None, list[int], set[int]]:
        """Outputs ``select(flag, a, b)`` marked LAZY (the gradient
        transform's Aδ-or-AD choice): the values only ``a`` needs are
        computed inside ``if (any(flag))``, so that a block of pixels none
        of which samples a jump skips them.  Returns (flag, those outputs,
        the values that wait)."""
        prog = self.program
        flag, outs = lazy_selects(prog, self.wanted)
        if flag is None or self.part not in ("whole", "eager"):
            return None, [], set()
        # (in a split's first kernel: its AD side's ``select(reaches, AD,
        # 0)``, skipped where the pixels' branches reach no parameter)
        eager_roots = [flag] + [prog.instrs[v].args[2] for v in outs] + \
            [v for _, v in self.wanted if v not in outs] + \
            ([self.split_flag] if self.split_flag is not None else [])
        eager = live_values(prog, eager_roots)
        adelta_side = live_values(prog, [prog.instrs[v].args[1] for v in outs])
        waiting = {k for k, site in self.emitted() if site == CENTRE and adelta_side[k] and not eager[k]}
        return flag, outs, waiting - self.rolling - set(outs)

    def emit_centre_values(self, rows, every_site: bool = False) -> None:
        """Row y's values at the pixel itself (with ``every_site``, at every
        offset), in order, the lazy ones in their block after the rest."""
        waiting = self.lazy | set(self.lazy_outputs)
        for k, site in rows:
            if (every_site or site == CENTRE) and not (site == CENTRE and k in waiting):
                self.emit_value(k, self.place(site))
        if not self.lazy_outputs:
            return
        w, prog = self.w, self.program
        for v in self.lazy_outputs:
            t = self.em.type_name(prog.instrs[v].type, self.width_of(v))
            w.line(f"{t} {self.name(v, CENTRE)} = {self.ref(prog.instrs[v].args[2], CENTRE, self.width_of(v))};")
        what = "some pixel samples a jump: the Aδ gradient" if self.part == "whole" else \
            "some pixel's branches reach a parameter: the AD gradient"
        with w.block(f"if ({self._lazy_test()}) {{  // {what}"):
            for k, site in rows:
                if site == CENTRE and k in self.lazy:
                    self.emit_value(k, self.place(site))
            for v in self.lazy_outputs:
                w.line(f"{self.name(v, CENTRE)} = {self.op_expr(v, CENTRE, self.width_of(v))};",
                       prog.spans[v])

    def _leaf_count(self, op: Op) -> int:
        attrs = [ins.attr for k, ins in enumerate(self.program.instrs)
                 if ins.op is op and self.need[k]]
        return max(attrs) + 1 if attrs else 0

    # ------------------------------------------------------------ naming

    def name(self, k: int, site) -> str:
        """The variable holding value ``k`` at pixel offset ``site``."""
        if site is None:
            return f"{self.prefix}v{k}"
        if not self.shared:
            return f"{self.prefix}v{k}{_site_suffix(site)}"
        if site == (0, 1):
            return f"n_v{k}"
        if site == (0, -1):
            return f"p_v{k}"
        return f"c_v{k}" if k in self.rolling else f"v{k}"

    def width_of(self, k: int) -> int:
        if self.gathered:
            return self.vw if self.classes[k] != INVARIANT else 1
        return self.vw if self.classes[k] == LANE else 1

    def ref(self, a: int, site, width: int) -> str:
        """Value ``a`` as seen from ``site``, broadcast to ``width`` lanes."""
        ins = self.program.instrs[a]
        if ins.op is Op.CONST:
            expr = self.em.literal(ins)
        else:
            expr = self.name(a, place_of(self.classes[a], site))
        if width > 1 and self.width_of(a) == 1:
            expr = f"({self.em.type_name(ins.type, width)})({expr})"
        return expr

    # ------------------------------------------------------------ values

    def emit_value(self, k: int, place: _Place) -> None:
        ins = self.program.instrs[k]
        if ins.op is Op.CONST:
            return
        site = place_of(self.classes[k], place.site)
        width = self.width_of(k)
        expr = self.leaf_expr(k, place, width) if ins.op in LEAVES else self.op_expr(k, site, width)
        text = self.em.declaration(self.em.type_name(ins.type, width), self.name(k, site), expr)
        note = self.program.names.get(k)
        if ins.op is Op.NB:
            note = f"nb {NEIGHBOUR_NAMES[ins.attr]} of v{ins.args[0]}"
        self.w.line(text + (f"  // {note}" if note else ""), self.program.spans[k])

    def op_expr(self, k: int, site, width: int) -> str:
        ins = self.program.instrs[k]
        target = operand_site(ins, site, self.shared)
        args = [self.ref(a, target, width) for a in ins.args]
        if ins.op is not Op.NB:
            return self.em.spell(self.program, k, args, width)
        if target == site and width > 1 and self.classes[ins.args[0]] == LANE:
            return self.lane_shift(args[0], NEIGHBOURS[ins.attr][1], self.em.type_name(ins.type, width))
        return args[0]

    def lane_shift(self, vector: str, step: int, type_name: str) -> str:
        """The x+1 (step 1) or x-1 (step -1) neighbour of every lane; the
        edge lanes (never written) repeat their own value."""
        last = self.vw - 1
        if step > 0:
            return _splice(type_name, [(vector, list(range(1, self.vw)) + [last])])
        return _splice(type_name, [(vector, [0] + list(range(last)))])

    def leaf_expr(self, k: int, place: _Place, width: int) -> str:
        ins = self.program.instrs[k]
        op, real = ins.op, self.em.type_name("f", width)
        half = self.em.float_literal(0.5)
        if op is Op.PARAM:
            return f"params[{ins.attr}]"
        if op is Op.SCALE:
            return f"scales[{ins.attr}]"
        if op is Op.UNIFORM:
            return f"u{self.uniforms.index(ins.attr)}"
        if op is Op.COORD and ins.attr == 0:
            return f"({vconvert(place.px, real)} + {half})"
        if op is Op.COORD:
            if self.gathered:
                return f"({vconvert(place.py, real)} + {half})"
            return f"(({self.real})({place.py}) + {half})"
        if op is Op.NOISE:
            noise = (f"adelta_noise{width}(seed, iteration, {int(ins.attr)}u, {place.px}, "
                     f"(int{width})({place.py}))")
            return vconvert(noise, real) if self.em.fp64 else noise
        if op is Op.SEED:
            j = self.seeds.index(ins.attr)
            if self.gathered:
                return f"adelta_gather_{self.real}{self.vw}(seed{j}, pix)"
            return f"adelta_load_{self.real}{self.vw}(lanes, seed{j} + {place.py} * W + x0)"
        raise self.em.unsupported(self.program, k, "is not a leaf the OpenCL backend knows")

    # ------------------------------------------------------------ rows

    def place(self, site) -> _Place:
        if site is None:
            return _Place(None, "px", "y")
        if self.shared:       # shared values are named by site but computed at the next row
            return _Place(site, "px", "y + 1" if site == (0, 1) else "y")
        return _Place(site, _offset("px", site[0]), _offset("py" if self.gathered else "y", site[1]))

    def write_rows(self) -> None:
        w = self.w
        emitted = self.emitted()
        invariants = [k for k, site in emitted if site is None]
        if invariants:
            w.line("// kernel-invariant values, computed once per work-item")
            for k in invariants:
                self.emit_value(k, self.place(None))
        w.forget_source()
        rows = [(k, site) for k, site in emitted if site is not None]
        if self.gathered:
            vw = self.vw
            with w.block(f"for (int i0 = (int)get_global_id(0) * {vw}; i0 < n_edges; "
                         f"i0 += (int)get_global_size(0) * {vw}) {{"):
                w.line("// the listed pixels, one a lane")
                w.line(f"const int lanes = n_edges - i0 < {vw} ? n_edges - i0 : {vw};")
                w.line(f"const int{vw} at = adelta_load_index{vw}(edge_pixels, i0, lanes);")
                self.write_listed_coordinates()
                if self.reduce:
                    iota = ", ".join(str(i) for i in range(vw))
                    self.write_lane_mask(f"(int{vw})({iota}) < lanes")
                self.emit_centre_values(rows, every_site=True)
                self.emit_outputs()
            return
        if self.shared and self.rolling:
            self.write_rolling_rows(rows)
            return
        with w.block("for (int y = y0; y < y_end; ++y) {"):
            self.emit_centre_values(rows, every_site=True)
            self.emit_outputs()

    def write_listed_coordinates(self) -> None:
        """A gathered kernel's lane coordinates from the list's entries
        ``at`` (``y << 16 | x``: no vector division), and the pixels'
        indices."""
        vw = self.vw
        self.w.line(f"const int{vw} px = at & 0xFFFF;")
        self.w.line(f"const int{vw} py = at >> 16;")
        self.w.line(f"const int{vw} pix = py * W + px;")

    def write_case(self) -> None:
        """Everything of one listed vector (``lanes``, ``pix``, ``px``, ``py``
        and ``lane_ok`` already declared): the program's invariants, its
        values and its outputs (a case of ``_ClassKernelWriter``)."""
        emitted = self.emitted()
        for k, site in emitted:
            if site is None:
                self.emit_value(k, self.place(None))
        self.w.forget_source()
        self.emit_centre_values([(k, site) for k, site in emitted if site is not None], every_site=True)
        self.emit_outputs()

    def write_rolling_rows(self, rows) -> None:
        """The shared strategy's row loop: each iteration computes the
        rolling values of row y + 1, then (once the window holds rows y - 1,
        y and y + 1) the rest of row y, then rotates the window."""
        w = self.w
        for k in sorted(self.carried_current):
            t = self.em.type_name(self.program.instrs[k].type, self.width_of(k))
            names = ([f"p_v{k}"] if k in self.carried_previous else []) + [f"c_v{k}"]
            w.line(f"{t} " + ", ".join(f"{n} = ({t})(0)" for n in names) + ";")
        start = 2 if self.carried_previous else 1
        with w.block(f"for (int y = y0 - {start}; y < y_end; ++y) {{"):
            w.line("// row y + 1: values also needed at the rows above and below")
            for k, site in rows:
                if site == (0, 1):
                    self.emit_value(k, self.place(site))
            with w.block("if (y >= y0) {"):
                self.emit_centre_values(rows)
                self.emit_outputs()
            for k in sorted(self.rolling):
                if k in self.carried_previous:
                    w.line(f"p_v{k} = c_v{k};")
                if k in self.carried_current:
                    w.line(f"c_v{k} = n_v{k};")

    # ------------------------------------------------------------ outputs

    def emit_outputs(self) -> None:
        w = self.w
        w.line("// outputs")
        if not self.reduce and not self.gathered:
            w.line("const int pixel = y * W + x0;")
        if self.split_flag is not None:
            flag = self.ref(self.split_flag, CENTRE, self.vw)
            w.line(f"const int{self.vw} edge = {flag};  // pixels whose Aδ gradient the edge kernel computes")
            if self.masked:
                w.line(f"const {self.em.mask_type(self.vw)} away = lane_ok & ~{self._as_mask('edge')};")
        skipped_zero = self._lazy_outputs_skip_to_zero()
        later = []
        for j, (name, v) in enumerate(self.wanted):
            t = self.program.instrs[v].type
            value = self.ref(v, CENTRE, self.vw)
            if self.reduce:
                ins = self.program.instrs[v]
                if ins.op is Op.CONST and const_attr_value(ins) == 0:
                    continue   # acc + 0 is not folded (it would turn -0 into +0)
                mask = "away" if name in self.masked else "lane_ok"
                line = (f"acc{j} += {vselect(mask, self._as_real(value, t), f'({self.real}{self.vw})(0)')};"
                        f"  // {name}")
                if skipped_zero and v in self.lazy_outputs:
                    later.append(line)
                else:
                    w.line(line)
                continue
            if self.gathered:
                w.line(f"adelta_scatter_{self.real}{self.vw}({value}, lanes, pix, out{j});  // {name}")
                continue
            elem, stored = {"f": (self.real, value), "i": ("int", value),
                            "b": ("uchar", vconvert(f"({value} & 1)", f"uchar{self.vw}"))}[t]
            w.line(f"adelta_store_{elem}{self.vw}({stored}, lanes, out{j} + pixel);  // {name}")
        if later:   # outputs that are 0 where their block was skipped add nothing there
            with w.block(f"if ({self._lazy_test()}) {{"):
                for line in later:
                    w.line(line)
        if self.split_flag is not None:
            self.write_record()

    def write_record(self) -> None:
        """The first kernel's record of the pixels whose flag is set, each
        with its list's tag (``EDGE_TAGS``, ``CLASS_TAG``)."""
        w, vw = self.w, self.vw
        tag = f"(int{vw})({EDGE_TAGS['all axes']})"
        axes = axis_flags(self.program, self.split_flag) if self.tag_axes else None
        if axes is not None:
            sx, sy = (self.ref(a, CENTRE, vw) for a in axes)
            w.line(f"const int{vw} axis_tag = ({sx} & ~{sy} & (int{vw})({EDGE_TAGS['x only']})) | "
                   f"({sy} & ~{sx} & (int{vw})({EDGE_TAGS['y only']}));  // jumps along x only, y only")
            tag = "axis_tag"
        if self.jump_word is not None:
            # the compaction reads the class from it (in the vector code,
            # working it out here made tf_logo_cast's first kernel 20% slower)
            tag = self.ref(self.jump_word, CENTRE, vw) + "  /* bit i: unit i differs at a neighbour */"
        w.line(f"if (adelta_any{vw}(edge)) n_edges = adelta_record{vw}(edge, {tag}, lanes, (y << 16) | x0, "
               "edge_pixels + edge_base, edge_tags + edge_base, n_edges);")

    def _lazy_outputs_skip_to_zero(self) -> bool:
        """Whether every lazy output is 0 where its block is skipped (the
        first kernel's ``select(reaches, AD, 0)``)."""
        skipped = [self.program.instrs[self.program.instrs[v].args[2]] for v in self.lazy_outputs]
        return bool(skipped) and all(ins.op is Op.CONST and const_attr_value(ins) == 0 for ins in skipped)

    def _lazy_test(self) -> str:
        flag = self.ref(self.lazy_flag, CENTRE, self.width_of(self.lazy_flag))
        return f"adelta_any{self.vw}({flag})" if self.width_of(self.lazy_flag) > 1 else flag

    def _as_real(self, value: str, ir_type: str) -> str:
        if ir_type == "f":
            return value
        masked = f"{value} & 1" if ir_type == "b" else value
        return vconvert(f"({masked})", f"{self.real}{self.vw}")

    # ------------------------------------------------------------ kernel

    def kernel_name(self) -> str:
        part = {"whole": "", "eager": "_eager", "edges": "_edges"}[self.part]
        axis = self.program.meta.get("axis") if self.gathered else None
        return f"adelta_{self.kind}{part}" + (f"_{axis}" if axis else "") + ("_sum" if self.reduce else "")

    def signature(self) -> list[str]:
        r = self.real
        args = _leading_arguments(r, self.uniforms, self.seeds)
        if self.part == "eager":
            args += ["__global int* edge_count /* [work-item] */",
                     "__global int* edge_pixels /* [work-item][pixels per work-item]: y << 16 | x */",
                     "__global int* edge_tags /* beside edge_pixels: each pixel's list */"]
        elif self.gathered:
            args += ["__global const int* edge_total /* [1]: pixels listed */",
                     "__global const int* edge_pixels /* y << 16 | x */"]
            if self.reduce:
                args.append("const int first_group /* of this kernel's sums in partial */")
        if self.reduce:
            args.append(f"__global {r}* partial /* [group][{len(self.wanted)} outputs] */")
        else:
            elem = {"f": r, "i": "int", "b": "uchar"}
            args += [f"__global {elem[self.program.instrs[v].type]}* out{j} /* {name} */"
                     for j, (name, v) in enumerate(self.wanted)]
        return args

    def write(self) -> KernelSource:
        self.w.lines_from(self._header())
        self.w.lines_from(_helper_source(self.em.fp64, self.vw, self.margin, self.part))
        l0, l1 = self.local_size
        self.w.line("")
        self.w.line(f"__kernel __attribute__((reqd_work_group_size({l0}, {l1}, 1)))")
        args = self.signature()
        self.w.line(f"void {self.kernel_name()}(")
        for j, a in enumerate(args):
            self.w.line(f"    {a}{',' if j + 1 < len(args) else ')'}")
        with self.w.block("{"):
            self.write_body()
        return KernelSource(
            text=self.w.text(), name=self.kernel_name(), kind=self.kind, reduce=self.reduce,
            fp64=self.em.fp64, vector_width=self.vw, pixels_per_item=self.vw - 2 * self.margin,
            local_size=self.local_size, strategy=self.strategy, records_edges=self.part == "eager",
            n_params=self._leaf_count(Op.PARAM), n_scales=self._leaf_count(Op.SCALE),
            uniforms=list(self.uniforms), seeds=list(self.seeds),
            outputs=[(n, self.program.instrs[v].type) for n, v in self.wanted],
            line_spans=dict(self.w.line_spans))

    def _header(self) -> str:
        where = _source_names(self.program)
        layout = (f"{self.vw - 2 * self.margin} pixels per work-item, lanes overlap by "
                  f"{self.margin}" if self.margin else f"{self.vw} pixels per work-item")
        if self.gathered:
            layout = f"{self.vw} listed pixels per work-item"
        part = {"whole": "", "eager": " (AD side; records the pixels that sample a jump)",
                "edges": " (Aδ side of the recorded pixels)"}[self.part]
        return (f"// Generated by adelta from {where}: {self.kind} kernel{part}, "
                f"{self.real}{self.vw} ({layout}), "
                f"{'sums per work-group' if self.reduce else 'planar outputs'}"
                + (f", nb strategy: {self.strategy}." if self.kind == "gradient" else "."))

    def write_body(self) -> None:
        w, vw, m = self.w, self.vw, self.margin
        n_out = len(self.wanted)
        stride = vw - 2 * m
        if self.reduce:
            l0, l1 = self.local_size
            w.line(f"__local {self.real} scratch[{l0 * l1 * max(1, n_out)}];")
        if self.gathered:
            self.write_edges_body(n_out)
            return
        w.line(f"const int x0 = (int)get_global_id(0) * {stride};   // first pixel written")
        w.line("const int y0 = (int)get_global_id(1) * rows_per_item;")
        iota = ", ".join(str(i - m) for i in range(vw))
        w.line(f"const int{vw} px = x0 + (int{vw})({iota});")
        w.line(f"const int lanes = W - x0 < {stride} ? W - x0 : {stride};")
        w.line("const int y_end = y0 + rows_per_item < H ? y0 + rows_per_item : H;")
        if self.part == "eager":
            w.line("// this work-item's pixels that sample a jump, in raster order")
            w.line("const int item = (int)(get_global_id(1) * get_global_size(0) + get_global_id(0));")
            w.line(f"const int edge_base = item * {stride} * rows_per_item;")
            w.line("int n_edges = 0;")
        if not self.reduce:
            if self.part == "eager":
                w.line("edge_count[item] = 0;")
            w.line("if (x0 >= W || y0 >= H) return;")
            self.write_rows()
            if self.part == "eager":
                w.line("edge_count[item] = n_edges;")
            return
        self.write_lane_mask("(px >= x0) & (px < x0 + lanes)" if m else "px < x0 + lanes")
        self.write_accumulators(n_out)
        with w.block("if (x0 < W && y0 < H) {"):
            self.write_rows()
        if self.part == "eager":
            w.line("edge_count[item] = n_edges;")
        self.write_group_sum(n_out)

    def write_edges_body(self, n_out: int) -> None:
        """The edge kernel: a fixed number of work-items (one per group)
        take the list's vectors in turn, ``edge_total[0]`` pixels written
        by the compaction (no host round trip between the kernels); lane l
        of vector i is pixel ``edge_pixels[i * VW + l]`` (the last one
        repeated past the list's end, never written); every site is
        computed from the lane's own coordinates."""
        self.w.line("const int n_edges = edge_total[0];")
        if self.reduce:
            self.write_accumulators(n_out)
        self.write_rows()
        if self.reduce:
            self.write_group_sum(n_out)

    def _as_mask(self, ints: str) -> str:
        """An int-mask vector expression as the mask ``select`` takes for
        this kernel's reals."""
        return vconvert(f"({ints})", f"long{self.vw}") if self.em.fp64 else f"({ints})"

    def write_lane_mask(self, lane_ok: str) -> None:
        """The reduce kernels' mask of the lanes that are pixels to add."""
        self.w.line(f"const {self.em.mask_type(self.vw)} lane_ok = {self._as_mask(lane_ok)};")

    def write_accumulators(self, n_out: int) -> None:
        """The reduce kernels' per-output vector sums."""
        for j in range(n_out):
            self.w.line(f"{self.real}{self.vw} acc{j} = ({self.real}{self.vw})(0);")

    def write_group_sum(self, n_out: int) -> None:
        w = self.w
        l0, l1 = self.local_size
        w.line("// work-group sum of each output; the host adds the groups' sums")
        w.line("const int lid = (int)(get_local_id(1) * get_local_size(0) + get_local_id(0));")
        for j in range(n_out):
            w.line(f"scratch[lid * {n_out} + {j}] = adelta_hsum{self.vw}(acc{j});")
        w.line("barrier(CLK_LOCAL_MEM_FENCE);")
        with w.block("if (lid == 0) {"):
            first = "first_group + " if self.gathered else ""
            w.line(f"const int group = {first}(int)(get_group_id(1) * get_num_groups(0) + get_group_id(0));")
            with w.block(f"for (int j = 0; j < {n_out}; ++j) {{"):
                w.line(f"{self.real} s = 0;")
                w.line(f"for (int i = 0; i < {l0 * l1}; ++i) s += scratch[i * {n_out} + j];")
                w.line(f"partial[group * {n_out} + j] = s;")


def _leading_arguments(real: str, uniforms: list[str], seeds: list[str]) -> list[str]:
    """Every kernel's first arguments, in the order the runtime sets them
    (``OpenCLRuntime._arguments``)."""
    args = ["const int W", "const int H", "const int rows_per_item",
            f"__global const {real}* params", f"__global const {real}* scales",
            "const uint seed", "const uint iteration"]
    args += [f"const {real} u{j} /* {name} */" for j, name in enumerate(uniforms)]
    args += [f"__global const {real}* seed{j} /* {name} */" for j, name in enumerate(seeds)]
    return args


def _source_names(program: Program) -> str:
    """The .adsl files behind a program, for a kernel's first line."""
    sources = sorted({s.path for s in program.spans if s.line > 0})
    return ", ".join(p.rsplit("/", 1)[-1] for p in sources) or "an IR program"


class _ClassKernelWriter:
    """The kernel of the pixels sorted into jump classes: the runtime's
    compaction lists them class by class, each class padded to whole
    vectors (``class_vectors[v]``: vector v's class, and its valid lanes
    in bits 8 and up), and each of the kernel's work-items takes a run of
    the list's vectors (mostly of one class: one case's code in the
    instruction cache at a time) and switches to each vector's class's
    program (``jump_classes.class_program``,
    a ``_KernelWriter`` of part ``class`` per case, names prefixed apart).
    Each case computes from the pixel's inputs to the outputs on its own:
    no value lives across the switch but the sums."""

    def __init__(self, emitter: "OpenCLEmitter", programs: list[Program], kind: str, reduce: bool,
                 names: list[str]):
        self.em, self.kind, self.reduce = emitter, kind, reduce
        self.vw = emitter.vector_width
        self.real = "double" if emitter.fp64 else "float"
        self.w = SourceWriter()
        wanted = set(names)
        self.cases = [_KernelWriter(emitter, one, kind, reduce, [(n, v) for n, v in one.outputs if n in wanted],
                                    part="class", prefix=f"k{j}_")
                      for j, one in enumerate(programs)]
        self.uniforms = sorted(set().union(*(case.uniforms for case in self.cases)))
        self.seeds = sorted(set().union(*(case.seeds for case in self.cases)))
        for case in self.cases:
            case.w, case.uniforms, case.seeds = self.w, self.uniforms, self.seeds
        first = self.cases[0]
        self.outputs = [(n, first.program.instrs[v].type) for n, v in first.wanted]
        if any([n for n, _ in case.wanted] != [n for n, _ in self.outputs] for case in self.cases):
            raise ValueError("the jump classes' programs have different outputs")

    def kernel_name(self) -> str:
        return f"adelta_{self.kind}_edges_classes" + ("_sum" if self.reduce else "")

    def signature(self) -> list[str]:
        r = self.real
        args = _leading_arguments(r, self.uniforms, self.seeds)
        args += ["__global const int* class_total /* [1]: vectors listed */",
                 "__global const int* class_vectors /* class | valid lanes << 8 */",
                 "__global const int* class_pixels /* y << 16 | x, VW a vector */"]
        if self.reduce:
            args += ["const int first_group /* of this kernel's sums in partial */",
                     f"__global {r}* partial /* [group][{len(self.outputs)} outputs] */"]
        else:
            args += [f"__global {r}* out{j} /* {name} */" for j, (name, _) in enumerate(self.outputs)]
        return args

    def write(self) -> KernelSource:
        w, vw = self.w, self.vw
        first = self.cases[0]
        w.lines_from(f"// Generated by adelta from {_source_names(first.program)}: {self.kind} kernel (Aδ side of the recorded pixels, by jump class), {self.real}{vw} "
                     f"({vw} listed pixels of one class per work-item), "
                     f"{'sums per work-group' if self.reduce else 'planar outputs'}.")
        w.lines_from(_helper_source(self.em.fp64, vw, 0, "edges"))
        w.line("")
        w.line("__kernel __attribute__((reqd_work_group_size(1, 1, 1)))")
        args = self.signature()
        w.line(f"void {self.kernel_name()}(")
        for j, a in enumerate(args):
            w.line(f"    {a}{',' if j + 1 < len(args) else ')'}")
        with w.block("{"):
            n_out = len(self.outputs)
            if self.reduce:
                w.line(f"__local {self.real} scratch[{max(1, n_out)}];")
                first.write_accumulators(n_out)
            w.line("const int n_vectors = class_total[0];")
            # a run of the list per work-item, so that its vectors are mostly of one class (one case's
            # code in the instruction cache at a time)
            w.line("const int run = (n_vectors + (int)get_global_size(0) - 1) / (int)get_global_size(0);")
            w.line("const int v_end = min(n_vectors, ((int)get_global_id(0) + 1) * run);")
            with w.block("for (int v = (int)get_global_id(0) * run; v < v_end; ++v) {"):
                w.line("const int tag = class_vectors[v];")
                w.line("const int lanes = tag >> 8;")
                w.line(f"const int{vw} at = adelta_load_index{vw}(class_pixels, v * {vw}, {vw});"
                       "  // (padded: every lane a pixel of the class)")
                first.write_listed_coordinates()
                if self.reduce:
                    iota = ", ".join(str(i) for i in range(vw))
                    first.write_lane_mask(f"(int{vw})({iota}) < lanes")
                with w.block("switch (tag & 255) {"):
                    for j, case in enumerate(self.cases):
                        allowed = case.program.meta.get("jump_class", ())
                        what = f"unit v{allowed[0]} changes" if allowed else "no unit changes"
                        with w.block(f"case {j}: {{  // {what}"):
                            case.write_case()
                            w.line("break;")
            if self.reduce:
                first.write_group_sum(n_out)
        return KernelSource(
            text=w.text(), name=self.kernel_name(), kind=self.kind, reduce=self.reduce,
            fp64=self.em.fp64, vector_width=vw, pixels_per_item=vw, local_size=(1, 1), strategy="recompute",
            n_params=max(case._leaf_count(Op.PARAM) for case in self.cases),
            n_scales=max(case._leaf_count(Op.SCALE) for case in self.cases),
            uniforms=list(self.uniforms), seeds=list(self.seeds), outputs=list(self.outputs),
            line_spans=dict(w.line_spans))


def _offset(name: str, step: int) -> str:
    if step == 0:
        return name
    return f"{name} {'+' if step > 0 else '-'} {abs(step)}"


def _site_suffix(site) -> str:
    dx, dy = site
    out = ""
    for axis, step in (("x", dx), ("y", dy)):
        if step:
            out += f"_{axis}{'p' if step > 0 else 'm'}{abs(step) if abs(step) > 1 else ''}"
    return out
