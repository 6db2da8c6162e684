"""The C prelude: every helper function the kernels call, and the
runtime's own kernels.

``helper_source`` is what each emitted kernel starts with: numpy's
semantics where OpenCL's builtins differ (integer division by zero,
NaN-propagating ``min``/``max``, ``sign``, ``ftoi`` of NaN), the noise
generator, the PoCL 3.0 workarounds (``pocl_workarounds``), unaligned
row-segment loads and stores (``memory_helpers``) and, per kernel part, the
edge list's recording (eager) or gathering (edges) helpers.

``compact_source`` and ``sum_source`` are the runtime's kernels: the
compaction of a lazy split's per-work-item pixel lists into one list per
edge kernel (decoding the tags of ``abi.EDGE_TAGS``), and the float64 sums
of per-work-group partial sums.  Their signatures are the ABI's
(``abi.COMPACT_ARGUMENTS``, ``abi.sum_arguments``).
"""

from __future__ import annotations

import functools

from adelta.emit.opencl.abi import CLASS_TAG, COMPACT_ARGUMENTS, EDGE_TAGS, MAX_CLASSES, kernel_declaration, \
    sum_arguments
from adelta.emit.opencl.spelling import LANEWISE_MATH, SWIZZLE as _SWIZZLE, vconvert, vselect
from adelta.ir.noise import OPENCL_SOURCE as NOISE_SOURCE


def helper_source(fp64: bool, vw: int, margin: int, part: str = "whole") -> str:
    """Helper functions with the reference semantics, scalar and vector."""
    parts = ["#pragma OPENCL EXTENSION cl_khr_fp64 : enable"] if fp64 else []
    parts += ["#pragma OPENCL FP_CONTRACT OFF", NOISE_SOURCE.strip("\n")]
    real = "double" if fp64 else "float"
    parts += [_scalar_helpers(real), _vector_helpers(real, vw, fp64),
              pocl_workarounds(real, vw, fp64), memory_helpers(real, vw, margin)]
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


def pocl_workarounds(real: str, w: int, fp64: bool) -> str:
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


def memory_helpers(real: str, w: int, margin: int) -> str:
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


# ---------------------------------------------------------------- the runtime's kernels

# Copies each work-item's recorded pixels into the edge kernels' lists by
# their tags (EDGE_TAGS); with jump classes (n_classes: the units and
# "none") a tag is the word of the units that change around the pixel, and
# the pixels where one unit or none does go to the classes' list, class by
# class, each class padded to whole vectors with its last pixel, with the
# class and valid lanes of each vector beside (class | lanes << 8).
_COMPACT_BODY = """{
    // one work-item: the lists one after the other, in work-item order
    if (get_global_id(0) != 0) return;
    int n0 = 0, n1 = 0, n2 = 0;
    int in_class[MAX_CLASSES], at[MAX_CLASSES];
    for (int c = 0; c < n_classes; ++c) in_class[c] = 0;
    for (int item = 0; item < items; ++item) {
        const int n = edge_count[item];
        __global const int* pixel = edge_pixels + item * capacity;
        __global int* tag = edge_tags + item * capacity;
        for (int i = 0; i < n; ++i) {
            const int t = tag[i] = list_of(tag[i], n_classes);   // (kept for the second pass)
            if (t == ALL_AXES) all_axes[n0++] = pixel[i];
            else if (t == X_ONLY) x_only[n1++] = pixel[i];
            else if (t == Y_ONLY) y_only[n2++] = pixel[i];
            else in_class[t - CLASS_TAG]++;
        }
    }
    n_all_axes[0] = n0;
    n_x_only[0] = n1;
    n_y_only[0] = n2;
    int vectors = 0, classified = 0;
    for (int c = 0; c < n_classes; ++c) {
        at[c] = vectors * VW;
        classified += in_class[c];
        for (int left = in_class[c]; left > 0; left -= VW) class_vectors[vectors++] = c | ((left < VW ? left : VW) << 8);
    }
    n_class_vectors[0] = vectors;
    if (classified == 0) return;
    for (int item = 0; item < items; ++item) {
        const int n = edge_count[item];
        __global const int* pixel = edge_pixels + item * capacity;
        __global const int* tag = edge_tags + item * capacity;
        for (int i = 0; i < n; ++i) {
            const int t = tag[i];
            if (t >= CLASS_TAG) class_pixels[at[t - CLASS_TAG]++] = pixel[i];
        }
    }
    for (int c = 0; c < n_classes; ++c) {
        if (in_class[c] == 0) continue;
        const int last = class_pixels[at[c] - 1];
        for (int j = in_class[c]; j % VW; ++j) class_pixels[at[c]++] = last;
    }
}
"""
_LIST_OF = """
inline int list_of(const int tag, const int n_classes) {
    if (n_classes == 0) return tag;
    if (tag & (tag - 1)) return ALL_AXES;   // several units change: the general list
    // one unit (a power of two: its exponent, read from its float) or none
    return CLASS_TAG + (tag ? (as_int((float)tag) >> 23) - 127 : n_classes - 1);
}
"""


@functools.lru_cache(maxsize=None)
def compact_source(vector_width: int) -> str:
    """The compaction kernel ``adelta_compact`` for edge kernels of
    ``vector_width`` lanes (made once: the runtime asks at every call)."""
    text = _LIST_OF + "\n" + "\n".join(kernel_declaration("adelta_compact", COMPACT_ARGUMENTS, None)) + "\n" + \
        _COMPACT_BODY
    for token, value in (("MAX_CLASSES", MAX_CLASSES), ("CLASS_TAG", CLASS_TAG), ("VW", vector_width),
                         ("ALL_AXES", EDGE_TAGS["all axes"]), ("X_ONLY", EDGE_TAGS["x only"]),
                         ("Y_ONLY", EDGE_TAGS["y only"])):
        text = text.replace(token, str(value))
    return text


# Sums each column of one or two row-major tables of per-group partial
# sums in float64, in row order: work-item j < cols_a takes column j of a,
# the next cols_b work-items the columns of b.
_SUM_BODY = """{
    const int j = (int)get_global_id(0);
    __global const REAL* t = j < cols_a ? a : b;
    const int rows = j < cols_a ? rows_a : rows_b;
    const int cols = j < cols_a ? cols_a : cols_b;
    const int col = j < cols_a ? j : j - cols_a;
    if (col >= cols) return;
    double s = 0.0;
    for (int i = 0; i < rows; ++i) s += (double)t[i * cols + col];
    out[j] = s;
}
"""


@functools.lru_cache(maxsize=None)
def sum_source(real: str) -> str:
    """The column sums ``adelta_sum_columns`` of tables of ``real``."""
    return ("#pragma OPENCL EXTENSION cl_khr_fp64 : enable\n" +
            "\n".join(kernel_declaration("adelta_sum_columns", sum_arguments(real), None)) + "\n" +
            _SUM_BODY.replace("REAL", real))
