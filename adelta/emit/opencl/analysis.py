"""The IR analyses the OpenCL kernel writers schedule a program by.

Every value falls in a class (``value_classes``; the edge kernels'
``gathered_classes``): INVARIANT (computed once per work-item), ROW (once
per row), LANE (a vector, one lane per pixel) and, in the edge kernels,
COLUMN (x only).  ``demanded_sites`` gives, for every value, the pixel
offsets at which the outputs need it (``nb`` reads a neighbour's);
``sharing_possible`` says whether the shared strategy applies,
``lazy_selects`` finds the gradient's ``select(flag, Aδ, AD)`` outputs and
``lazy_sides`` the values each side of them needs.  These read a program;
they build none.
"""

from __future__ import annotations

from adelta.ir.ops import LEAVES, NEIGHBOURS, Op
from adelta.ir.passes import live_values
from adelta.ir.program import LAZY, Program

INVARIANT, ROW, LANE, COLUMN = 0, 1, 2, 3
CENTRE = (0, 0)


def value_classes(program: Program) -> list[int]:
    """INVARIANT, ROW or LANE for every value (see the package docstring):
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


def lazy_sides(program: Program, flag: int, outs: list[int], others: list[int]) -> tuple[list[bool], list[bool]]:
    """For the lazy outputs ``outs`` of ``flag`` (``lazy_selects``): per
    value, whether the flag, the outputs' AD sides or the roots ``others``
    need it (computed whatever the flag), and whether their Aδ sides do."""
    eager = live_values(program, [flag] + [program.instrs[v].args[2] for v in outs] + list(others))
    return eager, live_values(program, [program.instrs[v].args[1] for v in outs])
