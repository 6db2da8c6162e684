"""Where a value may be non-zero: a condition, from the program's selects.

The AD gradient of a shader whose geometry is discontinuous is zero over
most of the image: the adjoint of a colour reaches a parameter only
through the branches that pixel takes (a ring's colour where that ring
is in front, a box's shading where the ray hits it), and the background
reaches none.  ``nonzero_condition`` finds, for a value, a Boolean
condition outside which it is exactly zero, as a disjunction of
"select condition c holds" (TRUE) and "it does not" (FALSE) atoms:

* ``select(c, x, 0)`` is non-zero only where c holds (and x is non-zero),
  ``select(c, 0, y)`` only where c does not (a condition that is the same
  at every pixel, such as a guard on a parameter, is no use and not taken);
* a product or a conjunction is non-zero only where both factors are
  (either factor's condition suffices: an adjoint's, which says which
  branches the pixel takes, rather than a partial's), a sum or a difference where
  either term is (the union), a quotient where its numerator is; negation,
  abs, sqrt and the conversions keep zero.

The gradient transform guards the AD side of its lazy outputs with it
(``select(nonzero, AD, 0)`` marked LAZY), so that a kernel skips the AD
work and its accumulation for a block of pixels none of which reaches a
parameter.  The condition is exact where the program's arithmetic is:
where it is false the value is 0, except that a zero times an infinity
is NaN in IEEE arithmetic and 0 here (the reverse pass multiplies
adjoints by possibly non-finite partials only behind a zero test).
"""

from __future__ import annotations

from adelta.ir.ops import Op
from adelta.ir.program import Builder, Program, const_attr_value

TRUE, FALSE = "true", "false"
MAX_ATOMS = 16          # a wider disjunction is taken as "anywhere"
ZERO_PRESERVING = frozenset({Op.NEG, Op.ABS, Op.SQRT, Op.BTOF, Op.ITOF, Op.BTOI})
ADDITIVE = frozenset({Op.ADD, Op.SUB})
PIXEL_LEAVES = frozenset({Op.COORD, Op.SEED, Op.NOISE})


def _breadth(condition) -> int:
    """How often a condition is guessed to hold: an untaken branch (FALSE)
    is the common case, a taken one the rare."""
    return sum(3 if kind == FALSE else 1 for kind, _ in condition)


def _tighter(a, b):
    """The narrower of two sufficient conditions (None: anywhere); the
    first on a tie."""
    if a is None:
        return b
    if b is None:
        return a
    return a if _breadth(a) <= _breadth(b) else b


def _union(a, b):
    if a is None or b is None:
        return None
    out = a | b
    return out if len(out) <= MAX_ATOMS else None


def nonzero_conditions(program: Program, usable=lambda c: True) -> list:
    """Per value: None (may be non-zero anywhere), or a frozenset of atoms
    (TRUE, c) / (FALSE, c) outside whose disjunction it is exactly zero
    (the empty set: it is zero everywhere); atoms only of the conditions
    c that ``usable`` allows (the ones a kernel computes anyway)."""
    out: list = []
    varies: list[bool] = []   # depends on the pixel: a condition on anything else skips nothing
    seeded: list[bool] = []   # depends on the seeds: an adjoint, not a partial
    for ins in program.instrs:
        op, args = ins.op, ins.args
        varies.append(op in PIXEL_LEAVES or any(varies[a] for a in args))
        seeded.append(op is Op.SEED or any(seeded[a] for a in args))
        cond = None
        if op is Op.CONST:
            cond = frozenset() if const_attr_value(ins) in (0, False) else None
        elif op in ZERO_PRESERVING:
            cond = out[args[0]]
        elif op in ADDITIVE:
            cond = _union(out[args[0]], out[args[1]])
        elif op in (Op.MUL, Op.AND):
            x, y = args
            if seeded[y] and not seeded[x]:
                x, y = y, x
            # an adjoint times a partial: the adjoint's condition (which
            # branches the pixel takes) first, the partial's (a kink of the
            # local function: which face a box's normal is) only without it
            cond = _tighter(out[x], out[y]) if seeded[x] == seeded[y] or out[x] is None else out[x]
        elif op is Op.DIV:
            cond = out[args[0]]
        elif op is Op.SELECT:
            c, x, y = args
            atoms = varies[c] and usable(c)
            taken = frozenset({(TRUE, c)}) if atoms else None
            untaken = frozenset({(FALSE, c)}) if atoms else None
            zero_test = _zero_test(program, c)
            if zero_test is not None and out[x] == frozenset():
                # select(a == 0, 0, y): the reverse pass's guard of a product
                # with an adjoint a, non-zero only where a is
                untaken = _tighter(out[zero_test], untaken)
            if out[y] == frozenset():
                cond = _tighter(out[x], _tighter(out[c], taken))
            elif out[x] == frozenset():
                cond = _tighter(out[y], untaken)
            else:
                cond = _union(out[x], out[y])
        out.append(cond)
    return out


def _zero_test(program: Program, c: int) -> int | None:
    """a if c is ``a == 0`` (either order)."""
    ins = program.instrs[c]
    if ins.op is not Op.EQ:
        return None
    for a, z in (ins.args, ins.args[::-1]):
        zi = program.instrs[z]
        if zi.op is Op.CONST and const_attr_value(zi) == 0:
            return a
    return None


def nonzero_condition(b: Builder, values: list[int], usable=lambda c: True) -> int | None:
    """A Boolean value of ``b``'s program that holds wherever one of
    ``values`` may be non-zero, from the conditions ``usable`` allows;
    None where that is anywhere (or the values are all constant)."""
    conditions = nonzero_conditions(b.program, usable)
    union = frozenset()
    for v in values:
        union = _union(union, conditions[v])
        if union is None:
            return None
    if not union:
        return None
    mask = b.b(False)
    for kind, c in sorted(union):
        mask = b.or_(mask, c if kind == TRUE else b.not_(c))
    return mask
