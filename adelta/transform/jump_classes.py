"""Jump classes: an edge pixel's gradient program specialised to the one
decision of the shader that changes around it.

The Aδ gradient of an edge pixel reads its four neighbours' values, and the
general gradient program tests every discontinuity of the shader for a
flip towards each of them.  At most edge pixels a single Boolean decision
of the shader changes between the pixel and its neighbours (one shape's
edge): every other decision has the same value at all five samples.

The *units* are the forward program's Boolean values that vary over the
image and are read by something other than Boolean logic (a select's
condition, a conversion to a number) or by nothing in the forward program
at all; each owns the Booleans only it reads through Boolean logic (the
comparisons and the ANDs and ORs combining them).  ``class_program(program,
allowed)`` is the gradient program at pixels where no unit outside
``allowed`` changes towards any neighbour: every neighbour value is written
out as its computation at the neighbour's coordinates, in which the other
units, and the Booleans that only they own, take the pixel's own value
(``pinned_values``).  Their flip tests fold to false, and their rules,
liveness tests and neighbour copies drop out: on celtic_knot a pixel where
one ring's band edge changes needs ~460 values instead of ~4600.

Exactness.  A unit that does not change has the pixel's value at every
neighbour, so giving it that value is exact, and so is every neighbour
value computed from exact ones.  A Boolean that an unchanged unit owns may
itself change (a ring's ``d < 0`` flips where the ring's band is hidden
behind another ring's, and the unit ``d < 0 && z > best`` stays false): its
neighbour value then reaches only its owners' neighbour values (pinned:
exact) and the rules and liveness tests of the Booleans in between, all of
which the owner's own jump gates (``rule_select`` and ``rule_boolean``
multiply by it, ``live_operands`` requires it): they are zero in the
general program too.  The two programs agree at such pixels up to the sign
of zero terms (``tests/test_jump_classes.py`` checks it on the corpus).
Only the Aδ side of the class program's outputs (the lazy selects' second
operand) is meant: its lazy flag is not exact.

The gradient transform packs the units' values into int words
(``pack_units``; its lazy flag tests them for changes towards the
neighbours, ``gradient.sampled_anything``); where one word holds them all,
``changed_units`` gives the word whose bit i is set where unit i differs
from its value at some neighbour, from the flag's own tests: the first
kernel of a split gradient sorts its edge pixels into classes by it.
"""

from __future__ import annotations

from adelta.ir.ops import NEIGHBOURS, Op
from adelta.ir.passes import FORWARD_VALUES, eliminate_dead_code, live_values
from adelta.ir.program import LAZY, ORDER_COMPARISONS, Builder, Instr, Program

MAX_UNITS = 31  # units packed into one int word (``pack_units``): a program with classes has one
UNITS_WORD = ("jump-units",)  # attr of an ``add word, 0``: the word of packed units (``pack_units``)
VARYING_LEAVES = (Op.COORD, Op.NOISE)
LOGIC = frozenset({Op.AND, Op.OR, Op.XOR, Op.NOT})


def _is_logic(program: Program, ins: Instr) -> bool:
    """Boolean logic: its rules multiply by its own jump (``rule_boolean``;
    NOT jumps with its operand; a comparison of Booleans passes nothing).
    A select of Booleans is not: it passes its adjoint to the taken branch
    whether or not it jumps."""
    if ins.op in LOGIC:
        return True
    return ins.type == "b" and ins.op in ORDER_COMPARISONS and program.instrs[ins.args[0]].type == "b"


def forward_count(program: Program) -> int:
    """How many of a gradient program's values are its forward program's."""
    try:
        return program.meta[FORWARD_VALUES]
    except KeyError:
        raise ValueError("not a gradient program (no forward values recorded)") from None


def _varying(program: Program, n: int) -> list[tuple[bool, bool]]:
    """Per forward value: (varies along x, varies along y)."""
    out: list[tuple[bool, bool]] = []
    for ins in program.instrs[:n]:
        if ins.op is Op.COORD:
            out.append((ins.attr == 0, ins.attr == 1))
        elif ins.op is Op.NOISE:
            out.append((True, True))
        else:
            out.append((any(out[a][0] for a in ins.args), any(out[a][1] for a in ins.args)))
    return out


def units_of(program: Program, n: int | None = None) -> list[int]:
    """The units among ``program``'s first ``n`` values (default: all, a
    forward program), in program order."""
    n = len(program.instrs) if n is None else n
    varying = _varying(program, n)
    logic_users = [True] * n   # every forward user is Boolean logic
    used = [False] * n
    for ins in program.instrs[:n]:
        logic = _is_logic(program, ins)
        for a in ins.args:
            used[a] = True
            logic_users[a] = logic_users[a] and logic
    return [k for k, ins in enumerate(program.instrs[:n])
            if ins.type == "b" and any(varying[k]) and (not used[k] or not logic_users[k])]


def pack_units(b: Builder, units: list[int]) -> int:
    """An int word of the units' values, bit i unit i (at most
    ``MAX_UNITS``), marked ``UNITS_WORD`` so that ``jump_units`` reads the
    units back from it."""
    if len(units) > MAX_UNITS:
        raise ValueError(f"{len(units)} units do not fit one word of {MAX_UNITS} bits")
    zero = b.i(0)
    word = zero
    for bit, u in enumerate(units):
        word = b.add(word, b.select(u, b.i(1 << bit), zero))
    return b._add(Instr(Op.ADD, (word, zero), "i", UNITS_WORD))


def _units_word(program: Program) -> int | None:
    """The program's word of packed units, where it has exactly one."""
    words = [k for k, ins in enumerate(program.instrs) if ins.attr == UNITS_WORD]
    return words[0] if len(words) == 1 else None


def jump_units(program: Program) -> list[int]:
    """The units of a gradient program, bit by bit of its one word of
    packed units; [] where it has none or several words, or where a
    unit's bit is not there to read (folded to a constant)."""
    word = _units_word(program)
    if word is None:
        return []
    bits: dict[int, int] = {}
    stack = list(program.instrs[word].args)   # (word, 0) in either order: add commutes
    while stack:
        ins = program.instrs[stack.pop()]
        if ins.op is Op.ADD:
            stack.extend(ins.args)
        elif ins.op is Op.SELECT:
            c, one, zero = ins.args
            value = program.instrs[one]
            if value.op is not Op.CONST or program.instrs[zero].op is not Op.CONST:
                return []
            bits[int(value.attr).bit_length() - 1] = c
        elif ins.op is not Op.CONST:
            return []
    return [bits[i] for i in range(len(bits))] if sorted(bits) == list(range(len(bits))) else []


def owners(program: Program, units: list[int]) -> dict[int, frozenset]:
    """{varying forward Boolean: the units that read it through Boolean
    logic (itself, if it is one)}."""
    n = forward_count(program)
    unit_set = set(units)
    out: dict[int, set] = {u: {u} for u in units}
    for k in range(n - 1, -1, -1):
        ins = program.instrs[k]
        if k not in out or not _is_logic(program, ins):
            continue
        for a in ins.args:
            if a not in unit_set:
                out.setdefault(a, set()).update(out[k])
    return {k: frozenset(v) for k, v in out.items()}


def pinned_values(program: Program, units: list[int], allowed) -> set[int]:
    """The Booleans that take the pixel's own value at the neighbours of a
    pixel where only the units ``allowed`` may change: those owned by
    other units only."""
    allowed = set(allowed)
    return {k for k, owned_by in owners(program, units).items() if not owned_by & allowed}


def class_program(program: Program, units: list[int], allowed) -> Program:
    """The Aδ side of ``program``'s lazy outputs (same names) at the pixels
    where no unit but ``allowed`` changes towards a neighbour (above), its
    neighbour reads written out: ``nb(k)`` becomes k's computation at the
    neighbour (an ``nb`` only of the coordinate and noise leaves remains),
    the pinned Booleans taking the pixel's own value."""
    n = forward_count(program)
    outputs = [(name, program.instrs[v].args[1]) for name, v in program.outputs
               if program.instrs[v].op is Op.SELECT and program.instrs[v].attr == LAZY]
    if not outputs:
        raise ValueError("a class program needs a gradient program with lazy outputs")
    varying = _varying(program, n)
    pinned = pinned_values(program, units, allowed)
    live = live_values(program, [v for _, v in outputs])   # (not the lazy flag's, nor the AD side's)

    def own(k: int, direction: int) -> bool:   # k's neighbour value is its own
        return k in pinned or not varying[k][NEIGHBOURS[direction][0]]

    # the forward values each direction's copies need, from the nb reads down
    needed: dict[int, set[int]] = {d: set() for d in NEIGHBOURS}
    stack = [(ins.args[0], ins.attr) for k, ins in enumerate(program.instrs)
             if live[k] and ins.op is Op.NB and ins.args[0] < n]
    while stack:
        k, d = stack.pop()
        if own(k, d) or k in needed[d]:
            continue
        needed[d].add(k)
        if program.instrs[k].op not in VARYING_LEAVES:
            stack.extend((a, d) for a in program.instrs[k].args)
    b = Builder()
    remap: dict[int, int] = {}
    copies: dict[tuple[int, int], int] = {}

    def at_neighbour(k: int, direction: int) -> int:
        return remap[k] if own(k, direction) else copies[(k, direction)]

    def emit(k: int) -> None:
        ins = program.instrs[k]
        b.span = program.spans[k]
        if ins.op is Op.NB and ins.args[0] < n:
            remap[k] = at_neighbour(ins.args[0], ins.attr)
        elif not ins.args:
            remap[k] = b._add(Instr(ins.op, (), ins.type, ins.attr))
        else:
            remap[k] = b.op(ins.op, *(remap[a] for a in ins.args), attr=ins.attr)

    for k in range(n):
        if live[k]:
            emit(k)
    for d, values in needed.items():   # the neighbours' copies, in order
        for v in sorted(values):
            ins = program.instrs[v]
            b.span = program.spans[v]
            copies[(v, d)] = b.op(Op.NB, remap[v], attr=d) if ins.op in VARYING_LEAVES else \
                b.op(ins.op, *(at_neighbour(a, d) for a in ins.args), attr=ins.attr)
    for k in range(n, len(program.instrs)):
        if live[k]:
            emit(k)
    b.program.outputs = [(name, remap[v]) for name, v in outputs]
    b.program.meta = {key: value for key, value in program.meta.items() if key != FORWARD_VALUES}
    b.program.meta["jump_class"] = tuple(sorted(allowed))
    out = eliminate_dead_code(b.program)
    out.meta.pop("remap", None)
    return out


def changed_units(program: Program) -> tuple[Program, int]:
    """(``program`` with one more value, that value): an int whose bit i
    is set where unit i (``jump_units``) differs from its value at some
    neighbour, the OR of the lazy flag's own per-axis tests of the word
    (which the builder's hash-consing finds: one more instruction)."""
    word = _units_word(program)
    if word is None:
        raise ValueError("the program has no single word of packed units")
    base = Program(list(program.instrs), list(program.spans), list(program.outputs), dict(program.names),
                   dict(program.meta))
    b = Builder(base)
    return b.program, b.op(Op.BITOR, *axis_changes(b, word))


def axis_changes(b: Builder, word: int) -> tuple[int, int]:
    """(bits of ``word`` that differ at x+1 or x-1, at y+1 or y-1)."""
    changes = [b.op(Op.BITXOR, word, b.op(Op.NB, word, attr=d)) for d in NEIGHBOURS]
    return b.op(Op.BITOR, changes[0], changes[1]), b.op(Op.BITOR, changes[2], changes[3])
