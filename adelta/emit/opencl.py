"""OpenCL C kernels from an IR program, vectorised across pixels.

PoCL on a CPU does not vectorise scalar code across work-items (see
``notes/stack.md``: scalar trig is ~8x slower than explicit ``float8``), so
the emitted kernels vectorise by hand: each work-item computes ``VW``
horizontally adjacent pixels (``VW`` = 8 by default, or 16) for a band of
rows, looping over the rows.  Every IR value falls in one of three classes:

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
of NaN), small helper functions with numpy's behaviour are emitted.
``FP_CONTRACT`` is off: one IR instruction is one rounding, as in numpy.

Kernels write each output to its own planar buffer (``out[y*W + x]``,
bottom row first) with ``vstoreN`` (the last, partial segment of a row
stores lane by lane), or, with ``reduce=True``, sum each output over the
image into one partial sum per work-group (local-memory reduction; the host
adds the partial sums in float64).

Gradient programs read forward values at neighbouring pixels through
``nb``.  Two strategies compute them:

``recompute``  evaluates the operand again at the neighbour's coordinates
               (centre, x+-1, y+-1) inside the work-item: simple, general
               (nested ``nb`` works), up to 5x the forward work;
``shared``     (default) shares work: the y neighbours come from a rolling
               window of three rows carried through the row loop (each row's
               forward values are computed once, for the row below, the row
               itself and the row above); the x neighbours come from the
               segment's own lanes plus a 2-lane halo (``x0-1`` and
               ``x0+VW``) spliced in with vector swizzles.  It needs every
               ``nb`` operand to be free of ``nb`` and seeds, and falls back
               to ``recompute`` otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from adelta.diagnostics import Span
from adelta.emit.clike import CLikeEmitter, SourceWriter, SpellContext
from adelta.ir.noise import OPENCL_SOURCE as NOISE_SOURCE
from adelta.ir.ops import LEAVES, NEIGHBOURS, NEIGHBOUR_NAMES, Op
from adelta.ir.program import Program

INVARIANT, ROW, LANE = 0, 1, 2
CENTRE = (0, 0)
HALO_WIDTH = 2            # lane 0: pixel x0 - 1, lane 1: pixel x0 + VW
VECTOR_WIDTHS = (2, 4, 8, 16)
STRATEGIES = ("shared", "recompute")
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
    vector_width: int
    local_size: tuple[int, int]
    strategy: str                   # how nb values are computed
    n_params: int
    n_scales: int
    uniforms: list[str]             # kernel argument order
    seeds: list[str]
    outputs: list[tuple[str, str]]  # (name, IR type), kernel argument order
    line_spans: dict[int, Span] = field(default_factory=dict)

    def source_line(self, line: int) -> str:
        lines = self.text.splitlines()
        return lines[line - 1] if 1 <= line <= len(lines) else ""


# ---------------------------------------------------------------- analysis

def value_classes(program: Program) -> list[int]:
    """INVARIANT, ROW or LANE for every value (see the module docstring)."""
    classes: list[int] = []
    for ins in program.instrs:
        if ins.op is Op.COORD:
            c = LANE if ins.attr == 0 else ROW
        elif ins.op in (Op.NOISE, Op.SEED):
            c = LANE
        elif ins.op in LEAVES:
            c = INVARIANT
        else:
            c = max(classes[a] for a in ins.args)
        classes.append(c)
    return classes


def place_of(value_class: int, site):
    """Where a value of this class must be computed for a pixel offset
    ``site`` = (dx, dy): invariants once (None), row values per row only."""
    if value_class == INVARIANT or site is None:
        return None
    if value_class == ROW:
        return (0, site[1])
    return site


def _shifted(site, direction: int):
    if site is None:
        return None
    axis, step = NEIGHBOURS[direction]
    return (site[0] + step, site[1]) if axis == 0 else (site[0], site[1] + step)


def demanded_sites(program: Program, roots: list[int], classes: list[int],
                   splice_x: bool = False) -> list[set]:
    """For every value, the pixel offsets at which the roots need it.
    ``splice_x``: an x neighbour is spliced from the segment's own lanes
    and a halo, so it also needs its operand at the unshifted offset."""
    need: list[set] = [set() for _ in program.instrs]
    for v in roots:
        need[v].add(place_of(classes[v], CENTRE))
    for k in range(len(program.instrs) - 1, -1, -1):
        ins = program.instrs[k]
        for site in need[k]:
            for a in ins.args:
                if ins.op is not Op.NB:
                    need[a].add(place_of(classes[a], site))
                    continue
                need[a].add(place_of(classes[a], _shifted(site, ins.attr)))
                if splice_x and NEIGHBOURS[ins.attr][0] == 0:
                    need[a].add(place_of(classes[a], site))
    return need


def _sharing_possible(program: Program, need: list[set]) -> bool:
    allowed = {None, CENTRE, (1, 0), (-1, 0), (0, 1), (0, -1)}
    for k, ins in enumerate(program.instrs):
        if not need[k] <= allowed:
            return False
        if ins.op is Op.NB and not need[k] <= {None, CENTRE}:
            return False
        if ins.op is Op.SEED and need[k] - {CENTRE}:
            return False
    return True


# ---------------------------------------------------------------- spellings

def _compare(symbol: str):
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        expr = f"{args[0]} {symbol} {args[1]}"
        if ctx.width == 1:
            return f"(-({expr}))"                       # 1/0 -> -1/0 mask
        if ctx.operands[0] == "f" and em.fp64:
            return f"convert_int{ctx.width}({expr})"    # double compares give long masks
        return f"({expr})"
    return spell


def _select(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
    if ctx.width == 1:
        return f"({args[0]} ? {args[1]} : {args[2]})"
    mask = args[0]
    if ctx.result == "f" and em.fp64:
        mask = f"convert_long{ctx.width}({mask})"
    return f"select({args[2]}, {args[1]}, {mask})"


def _to_float(masked: bool):
    def spell(em: "OpenCLEmitter", args, ctx: SpellContext) -> str:
        x = f"{args[0]} & 1" if masked else args[0]
        if ctx.width == 1:
            return f"(({ctx.fields['float']})({x}))"
        return f"convert_{ctx.fields['float']}({x})"
    return spell


def _wrapping(symbol: str) -> str:
    return "as_int{n}(as_uint{n}({0}) " + symbol + " as_uint{n}({1}))"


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
        Op.ABS: {"f": "fabs({0})", "i": "as_int{n}(abs({0}))"},
        Op.MIN: {"f": "adelta_fmin{n}({0}, {1})", "i": "min({0}, {1})"},
        Op.MAX: {"f": "adelta_fmax{n}({0}, {1})", "i": "max({0}, {1})"},
        Op.ROUND: "copysign(floor(fabs({0}) + {half}), {0})",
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

    def __init__(self, fp64: bool = False, vector_width: int = 8,
                 local_size: tuple[int, int] = (8, 1), strategy: str = "shared"):
        super().__init__(fp64)
        if vector_width not in VECTOR_WIDTHS:
            raise ValueError(f"vector width must be one of {VECTOR_WIDTHS}, not {vector_width}")
        if strategy not in STRATEGIES:
            raise ValueError(f"nb strategy must be one of {STRATEGIES}, not {strategy!r}")
        self.vector_width = vector_width
        self.local_size = tuple(local_size)
        self.strategy = strategy

    @classmethod
    def handled_ops(cls) -> frozenset[Op]:
        return cls.spelled_ops() | cls.LEAF_OPS | cls.STRUCTURAL_OPS

    # ------------------------------------------------------------ literals

    def nan_literal(self) -> str:
        return "NAN" if not self.fp64 else "(double)NAN"

    def inf_literal(self, negative: bool) -> str:
        inf = "INFINITY" if not self.fp64 else "(double)INFINITY"
        return f"(-{inf})" if negative else inf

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
        return _KernelWriter(self, program, kind, reduce, wanted).write()


def emit_source(program: Program, kind: str | None = None, *, fp64: bool = False,
                vector_width: int = 8, reduce: bool = False, strategy: str = "shared") -> str:
    """Readable OpenCL C for ``program`` (``adelta compile --emit opencl``)."""
    emitter = OpenCLEmitter(fp64=fp64, vector_width=vector_width, strategy=strategy)
    return emitter.emit(program, kind, reduce=reduce).text


# ---------------------------------------------------------------- helpers

def _helper_source(widths, fp64: bool, vw: int) -> str:
    """Helper functions with the reference semantics, per vector width."""
    parts = ["#pragma OPENCL EXTENSION cl_khr_fp64 : enable"] if fp64 else []
    parts += ["#pragma OPENCL FP_CONTRACT OFF", NOISE_SOURCE.strip("\n")]
    real = "double" if fp64 else "float"
    for w in sorted(widths):
        parts.append(_scalar_helpers(real) if w == 1 else _vector_helpers(real, w, fp64))
    parts.append(_memory_helpers(real, vw))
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
inline {real} adelta_fmin({real} a, {real} b) {{ return (a < b || isnan(a)) ? a : b; }}
inline {real} adelta_fmax({real} a, {real} b) {{ return (a > b || isnan(a)) ? a : b; }}
inline int adelta_ftoi({real} x) {{ return isnan(x) ? 0 : convert_int_sat_rtz(x); }}
"""


def _vector_helpers(real: str, w: int, fp64: bool) -> str:
    f, i, u = f"{real}{w}", f"int{w}", f"uint{w}"
    nan_mask = f"convert_int{w}(isnan(x))" if fp64 else "isnan(x)"
    return f"""
inline {i} adelta_idiv{w}({i} a, {i} b) {{
    const {i} by_zero = b == 0;
    const {i} wraps = (a == INT_MIN) & (b == -1);
    const {i} q = a / select(b, ({i})(1), by_zero | wraps);
    return select(q, ({i})(0), by_zero);
}}
inline {i} adelta_imod{w}({i} a, {i} b) {{
    return as_int{w}(as_uint{w}(a) - as_uint{w}(adelta_idiv{w}(a, b)) * as_uint{w}(b));
}}
inline {i} adelta_isign{w}({i} x) {{ return (x < 0) - (x > 0); }}
inline {f} adelta_fsign{w}({f} x) {{
    {f} r = select(x, ({f})(0), x == 0);
    r = select(r, ({f})(-1), x < 0);
    return select(r, ({f})(1), x > 0);
}}
inline {f} adelta_fmin{w}({f} a, {f} b) {{ return select(b, a, (a < b) | isnan(a)); }}
inline {f} adelta_fmax{w}({f} a, {f} b) {{ return select(b, a, (a > b) | isnan(a)); }}
inline {i} adelta_ftoi{w}({f} x) {{
    return select(convert_int{w}_sat_rtz(x), ({i})(0), {nan_mask});
}}
inline {u} adelta_pcg{w}({u} v) {{
    const {u} state = v * 747796405u + 2891336453u;
    const {u} word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}}
inline float{w} adelta_noise{w}(uint seed, uint iteration, uint component, {i} px, {i} py) {{
    const uint h0 = adelta_pcg(seed ^ adelta_pcg(iteration + component * 0x9E3779B9u));
    {u} h = adelta_pcg{w}(({u})(h0) ^ as_uint{w}(px));
    h = adelta_pcg{w}(h ^ (as_uint{w}(py) * 0x85EBCA6Bu));
    return convert_float{w}(h >> 8u) * (1.0f / 16777216.0f) - 0.5f;
}}
"""


def _memory_helpers(real: str, w: int) -> str:
    """Row-segment loads and stores that stop at the image's right edge."""
    out = []
    for elem in (real, "int", "uchar"):
        out.append(f"""
inline void adelta_store_{elem}{w}({elem}{w} v, int lanes, __global {elem}* p) {{
    if (lanes >= {w}) {{ vstore{w}(v, 0, p); return; }}
    {elem} t[{w}];
    vstore{w}(v, 0, t);
    for (int l = 0; l < lanes; ++l) p[l] = t[l];
}}""")
    out.append(f"""
inline {real}{w} adelta_load_{real}{w}(int lanes, __global const {real}* p) {{
    if (lanes >= {w}) return vload{w}(0, p);
    {real} t[{w}];
    for (int l = 0; l < {w}; ++l) t[l] = l < lanes ? p[l] : 0;
    return vload{w}(0, t);
}}
inline {real} adelta_hsum{w}({real}{w} v) {{
{_hsum_body(real, w)}
}}""")
    return "\n".join(out) + "\n"


def _hsum_body(real: str, w: int) -> str:
    lines, name, width = [], "v", w
    while width > 1:
        width //= 2
        t = real if width == 1 else f"{real}{width}"
        new = f"s{width}"
        lines.append(f"    const {t} {new} = {name}.lo + {name}.hi;")
        name = new
    lines.append(f"    return {name};")
    return "\n".join(lines)


def _splice(type_name: str, parts: list[tuple[str, list[int]]]) -> str:
    """A vector literal from lanes of named vectors, e.g.
    ``(float8)(c.s1234, c.s567, h.s1)``."""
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
    names refer to, the lane width and the pixel index expressions."""

    site: tuple[int, int]
    width: int
    px: str          # int vector: pixel x index of each lane
    py: str          # int: pixel y index of the row
    label: str


class _KernelWriter:
    """Writes one kernel; holds the analysis of the program it prints."""

    def __init__(self, emitter: OpenCLEmitter, program: Program, kind: str, reduce: bool,
                 wanted: list[tuple[str, int]]):
        self.em = emitter
        self.program = program
        self.kind = kind
        self.reduce = reduce
        self.wanted = wanted
        self.vw = emitter.vector_width
        self.real = "double" if emitter.fp64 else "float"
        self.classes = value_classes(program)
        roots = [v for _, v in wanted]
        self.strategy = emitter.strategy
        if self.strategy == "shared":
            self.need = demanded_sites(program, roots, self.classes, splice_x=True)
            if not _sharing_possible(program, self.need):
                self.strategy = "recompute"
        if self.strategy == "recompute":
            self.need = demanded_sites(program, roots, self.classes)
        self._check_seeds()
        self.rolling = self._rolling_values() if self.strategy == "shared" else set()
        self.halo = self._halo_values() if self.strategy == "shared" else set()
        self.carried_previous, self.carried_current = self._carried_values()
        self.uniforms = sorted({ins.attr for k, ins in enumerate(program.instrs)
                                if ins.op is Op.UNIFORM and self.need[k]})
        self.seeds = sorted({ins.attr for k, ins in enumerate(program.instrs)
                             if ins.op is Op.SEED and self.need[k]})
        self.w = SourceWriter()

    # ------------------------------------------------------------ analysis

    def _check_seeds(self) -> None:
        for k, ins in enumerate(self.program.instrs):
            if ins.op is Op.SEED and self.need[k] - {CENTRE}:
                raise self.em.unsupported(self.program, k, "is read at a neighbouring pixel "
                                          "(nb of a seed-dependent value)")

    def _rolling_values(self) -> set[int]:
        """Values needed at the rows above or below: computed once per row
        and carried through the row loop."""
        return {k for k, sites in enumerate(self.need) if sites & {(0, 1), (0, -1)}}

    def _carried_values(self) -> tuple[set[int], set[int]]:
        """The rolling values read at row y - 1 (kept in ``p_``) and at row
        y (kept in ``c_``); the rest are only read at row y + 1."""
        rolling, instrs = self.rolling, self.program.instrs
        previous, current = set(), set()
        for k, sites in enumerate(self.need):
            ins = instrs[k]
            if CENTRE in sites and k not in rolling:
                for a in ins.args:
                    if ins.op is Op.NB and NEIGHBOURS[ins.attr][0] == 1:
                        (previous if NEIGHBOURS[ins.attr][1] < 0 else set()).add(a)
                    else:
                        current.add(a)
            if k in self.halo:
                current.update(a for a in ins.args if self.classes[a] == ROW)
        current.update(v for _, v in self.wanted)
        previous &= rolling
        return previous, (current & rolling) | previous

    def _halo_values(self) -> set[int]:
        return {k for k, sites in enumerate(self.need)
                if self.classes[k] == LANE and sites & {(1, 0), (-1, 0)}}

    def _leaf_count(self, op: Op) -> int:
        attrs = [ins.attr for k, ins in enumerate(self.program.instrs)
                 if ins.op is op and self.need[k]]
        return max(attrs) + 1 if attrs else 0

    # ------------------------------------------------------------ naming

    def name(self, k: int, site) -> str:
        """The variable holding value ``k`` at pixel offset ``site``."""
        if site is None:
            return f"v{k}"
        if self.strategy == "shared":
            if site == (0, 1):
                return f"n_v{k}"
            if site == (0, -1):
                return f"p_v{k}"
            if site == CENTRE:
                return f"c_v{k}" if k in self.rolling else f"v{k}"
            return f"h_v{k}"
        return f"v{k}{_site_suffix(site)}"

    def width_of(self, k: int, site) -> int:
        if self.classes[k] != LANE:
            return 1
        if self.strategy == "shared" and site in ((1, 0), (-1, 0)):
            return HALO_WIDTH
        return self.vw

    def ref(self, a: int, site, width: int) -> str:
        """Value ``a`` as seen from ``site``, broadcast to ``width`` lanes."""
        ins = self.program.instrs[a]
        place = place_of(self.classes[a], site)
        expr = self.em.literal(ins) if ins.op is Op.CONST else self.name(a, place)
        if width > 1 and self.width_of(a, place) == 1:
            expr = f"({self.em.type_name(ins.type, width)})({expr})"
        return expr

    # ------------------------------------------------------------ values

    def emit_value(self, k: int, place: _Place) -> None:
        ins = self.program.instrs[k]
        if ins.op is Op.CONST:
            return
        site = place_of(self.classes[k], place.site)
        width = self.width_of(k, site)
        expr = self.leaf_expr(k, place, width) if ins.op in LEAVES else self.op_expr(k, site, width)
        type_name = self.em.type_name(ins.type, width)
        text = self.em.declaration(type_name, self.name(k, site), expr)
        note = self.program.names.get(k)
        if ins.op is Op.NB:
            note = f"nb {NEIGHBOUR_NAMES[ins.attr]} of v{ins.args[0]}"
        self.w.line(text + (f"  // {note}" if note else ""), self.program.spans[k])

    def op_expr(self, k: int, site, width: int) -> str:
        ins = self.program.instrs[k]
        if ins.op is Op.NB:
            return self.neighbour_expr(k, site, width)
        args = [self.ref(a, site, width) for a in ins.args]
        return self.em.spell(self.program, k, args, width)

    def neighbour_expr(self, k: int, site, width: int) -> str:
        ins = self.program.instrs[k]
        a = ins.args[0]
        if self.strategy == "recompute" or self.classes[a] != LANE or NEIGHBOURS[ins.attr][0] == 1:
            return self.ref(a, _shifted(site, ins.attr), width)
        centre, halo = self.name(a, CENTRE), self.name(a, (1, 0))
        type_name = self.em.type_name(ins.type, self.vw)
        lanes = list(range(self.vw))
        if NEIGHBOURS[ins.attr][1] > 0:     # x+1: lanes 1.. of the segment, then the right halo
            return _splice(type_name, [(centre, lanes[1:]), (halo, [1])])
        return _splice(type_name, [(halo, [0]), (centre, lanes[:-1])])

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
            return f"(convert_{real}({place.px}) + {half})"
        if op is Op.COORD:
            return f"(({self.real})({place.py}) + {half})"
        if op is Op.NOISE:
            n = "" if width == 1 else str(width)
            noise = (f"adelta_noise{n}(seed, iteration, {int(ins.attr)}u, {place.px}, "
                     f"(int{n})({place.py}))")
            return f"convert_{real}({noise})" if self.em.fp64 else noise
        if op is Op.SEED:
            j = self.seeds.index(ins.attr)
            return f"adelta_load_{self.real}{self.vw}(lanes, seed{j} + {place.py} * W + x0)"
        raise self.em.unsupported(self.program, k, "is not a leaf the OpenCL backend knows")

    # ------------------------------------------------------------ blocks

    def emit_block(self, values, place: _Place) -> None:
        for k in values:
            self.emit_value(k, place)

    def invariant_values(self) -> list[int]:
        return [k for k, sites in enumerate(self.need) if None in sites]

    def centre_place(self) -> _Place:
        return _Place(CENTRE, self.vw, "px", "y", "this row")

    def emit_row_recompute(self) -> None:
        """Every demanded (value, offset) computed where it is needed."""
        places = {}
        for k, sites in enumerate(self.need):
            for site in sorted(s for s in sites if s is not None):
                if site not in places:
                    places[site] = _Place(site, self.vw, _offset("px", site[0]),
                                          _offset("y", site[1]), _site_suffix(site))
                self.emit_value(k, places[site])
        self.emit_outputs()

    def emit_rows_shared(self) -> None:
        """Loop body of the shared strategy: the next row's rolling values,
        then (once the window is full) the centre row, then rotation."""
        nxt = _Place((0, 1), self.vw, "px", "y + 1", "next row")
        self.w.line("// values at row y + 1, carried to rows y and y - 1 by the rotation below")
        self.emit_block([k for k in range(len(self.program.instrs))
                         if k in self.rolling and self.classes[k] != INVARIANT], nxt)
        centre = self.centre_place()
        halo = _Place((1, 0), HALO_WIDTH, "px_halo", "y", "halo")
        with self.w.block("if (y >= y0) {"):
            for k, sites in enumerate(self.need):
                if CENTRE in sites and k not in self.rolling:
                    self.emit_value(k, centre)
                if k in self.halo:
                    self.emit_value(k, halo)
            self.emit_outputs()
        for k in sorted(self.rolling):
            if k in self.carried_previous:
                self.w.line(f"p_v{k} = c_v{k};")
            if k in self.carried_current:
                self.w.line(f"c_v{k} = n_v{k};")

    def carried_declarations(self) -> None:
        for k in sorted(self.carried_current):
            ins = self.program.instrs[k]
            t = self.em.type_name(ins.type, self.width_of(k, CENTRE))
            names = ([f"p_v{k}"] if k in self.carried_previous else []) + [f"c_v{k}"]
            self.w.line(f"{t} " + ", ".join(f"{n} = ({t})(0)" for n in names) + ";")

    def first_row_offset(self) -> int:
        if not self.rolling:
            return 0
        return 2 if self.carried_previous else 1

    # ------------------------------------------------------------ outputs

    def emit_outputs(self) -> None:
        self.w.line("// outputs")
        if not self.reduce:
            self.w.line("const int pixel = y * W + x0;")
        for j, (name, v) in enumerate(self.wanted):
            t = self.program.instrs[v].type
            value = self.ref(v, CENTRE, self.vw)
            if self.reduce:
                self.w.line(f"acc{j} += select(({self.real}{self.vw})(0), "
                            f"{self._as_real(value, t)}, lane_ok);  // {name}")
                continue
            elem, stored = {"f": (self.real, value), "i": ("int", value),
                            "b": ("uchar", f"convert_uchar{self.vw}({value} & 1)")}[t]
            self.w.line(f"adelta_store_{elem}{self.vw}({stored}, lanes, out{j} + pixel);  // {name}")

    def _as_real(self, value: str, ir_type: str) -> str:
        if ir_type == "f":
            return value
        masked = f"{value} & 1" if ir_type == "b" else value
        return f"convert_{self.real}{self.vw}({masked})"

    # ------------------------------------------------------------ kernel

    def kernel_name(self) -> str:
        return f"adelta_{self.kind}" + ("_sum" if self.reduce else "")

    def signature(self) -> list[str]:
        r = self.real
        args = ["const int W", "const int H", "const int rows_per_item",
                f"__global const {r}* params", f"__global const {r}* scales",
                "const uint seed", "const uint iteration"]
        args += [f"const {r} u{j} /* {name} */" for j, name in enumerate(self.uniforms)]
        args += [f"__global const {r}* seed{j} /* {name} */" for j, name in enumerate(self.seeds)]
        if self.reduce:
            args.append(f"__global {r}* partial /* [group][{len(self.wanted)} outputs] */")
        else:
            elem = {"f": r, "i": "int", "b": "uchar"}
            args += [f"__global {elem[self.program.instrs[v].type]}* out{j} /* {name} */"
                     for j, (name, v) in enumerate(self.wanted)]
        return args

    def write(self) -> KernelSource:
        widths = {1, self.vw} | ({HALO_WIDTH} if self.halo else set())
        self.w.lines_from(self._header())
        self.w.lines_from(_helper_source(widths, self.em.fp64, self.vw))
        l0, l1 = self.em.local_size
        self.w.line(f"__kernel __attribute__((reqd_work_group_size({l0}, {l1}, 1)))")
        args = self.signature()
        self.w.line(f"void {self.kernel_name()}(")
        for j, a in enumerate(args):
            self.w.line(f"    {a}{',' if j + 1 < len(args) else ')'}")
        with self.w.block("{"):
            self.write_body()
        n_params, n_scales = self._leaf_count(Op.PARAM), self._leaf_count(Op.SCALE)
        return KernelSource(
            text=self.w.text(), name=self.kernel_name(), kind=self.kind, reduce=self.reduce,
            fp64=self.em.fp64, vector_width=self.vw, local_size=self.em.local_size,
            strategy=self.strategy, n_params=n_params, n_scales=n_scales,
            uniforms=list(self.uniforms), seeds=list(self.seeds),
            outputs=[(n, self.program.instrs[v].type) for n, v in self.wanted],
            line_spans=dict(self.w.line_spans))

    def _header(self) -> str:
        sources = sorted({s.path for s in self.program.spans if s.line > 0})
        where = ", ".join(p.rsplit("/", 1)[-1] for p in sources) or "an IR program"
        return (f"// Generated by adelta from {where}: {self.kind} kernel, "
                f"{self.real}{self.vw} ({self.vw} pixels per work-item), "
                f"{'sums per work-group' if self.reduce else 'planar outputs'}, "
                f"nb strategy: {self.strategy}.")

    def write_body(self) -> None:
        w, vw = self.w, self.vw
        n_out = len(self.wanted)
        if self.reduce:
            l0, l1 = self.em.local_size
            w.line(f"__local {self.real} scratch[{l0 * l1 * max(1, n_out)}];")
        w.line(f"const int x0 = (int)get_global_id(0) * {vw};")
        w.line("const int y0 = (int)get_global_id(1) * rows_per_item;")
        iota = ", ".join(str(i) for i in range(vw))
        w.line(f"const int{vw} px = x0 + (int{vw})({iota});")
        if self.halo:
            w.line(f"const int2 px_halo = (int2)(x0 - 1, x0 + {vw});")
        w.line(f"const int lanes = min({vw}, W - x0);")
        w.line("const int y_end = min(y0 + rows_per_item, H);")
        if self.reduce:
            mask = f"convert_long{vw}(px < W)" if self.em.fp64 else "(px < W)"
            w.line(f"const {self.em.mask_type(vw)} lane_ok = {mask};")
            for j in range(n_out):
                w.line(f"{self.real}{vw} acc{j} = ({self.real}{vw})(0);")
            with w.block("if (x0 < W && y0 < H) {"):
                self.write_rows()
            self.write_group_sum(n_out)
        else:
            w.line("if (x0 >= W || y0 >= H) return;")
            self.write_rows()

    def write_rows(self) -> None:
        w = self.w
        invariants = self.invariant_values()
        if invariants:
            w.line("// kernel-invariant values, computed once per work-item")
            self.emit_block(invariants, _Place(None, 1, "px", "y", "invariant"))
        w.forget_source()
        if self.strategy == "shared" and self.rolling:
            self.carried_declarations()
            start = self.first_row_offset()
            with w.block(f"for (int y = y0 - {start}; y < y_end; ++y) {{"):
                self.emit_rows_shared()
        else:
            with w.block("for (int y = y0; y < y_end; ++y) {"):
                if self.strategy == "shared":
                    centre, halo = self.centre_place(), _Place((1, 0), HALO_WIDTH, "px_halo", "y", "halo")
                    for k, sites in enumerate(self.need):
                        if CENTRE in sites:
                            self.emit_value(k, centre)
                        if k in self.halo:
                            self.emit_value(k, halo)
                    self.emit_outputs()
                else:
                    self.emit_row_recompute()

    def write_group_sum(self, n_out: int) -> None:
        w = self.w
        l0, l1 = self.em.local_size
        local = l0 * l1
        w.line("// work-group sum of each output; the host adds the groups' sums")
        w.line("const int lid = (int)(get_local_id(1) * get_local_size(0) + get_local_id(0));")
        for j in range(n_out):
            w.line(f"scratch[lid * {n_out} + {j}] = adelta_hsum{self.vw}(acc{j});")
        w.line("barrier(CLK_LOCAL_MEM_FENCE);")
        with w.block("if (lid == 0) {"):
            w.line("const int group = (int)(get_group_id(1) * get_num_groups(0) + get_group_id(0));")
            with w.block(f"for (int j = 0; j < {n_out}; ++j) {{"):
                w.line(f"{self.real} s = 0;")
                w.line(f"for (int i = 0; i < {local}; ++i) s += scratch[i * {n_out} + j];")
                w.line(f"partial[group * {n_out} + j] = s;")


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
