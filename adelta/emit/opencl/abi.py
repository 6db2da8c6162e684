"""The kernel ABI: what passes between the emitted kernels and the runtime.

Declared once here, read by both sides:

* ``KernelSource``: a generated kernel and everything the runtime needs to
  launch it, its argument list (``arguments``) included;
* ``kernel_arguments``: every kernel's arguments, in order.  The kernel
  writers print them as the C signature (``Argument.declaration``,
  ``kernel_declaration``) and the runtime sets them from the same list
  (``bind``: each argument's ``role`` names the value it takes), so the
  two cannot drift apart;
* the arguments of the runtime's own kernels (``COMPACT_ARGUMENTS``,
  ``sum_arguments``), whose C lives in ``prelude``;
* the edge lists' encoding: a listed pixel is ``y << 16 | x``
  (``MAX_EDGE_LIST_SIDE``) with a tag beside it naming its list
  (``EDGE_TAGS``) or, with jump classes, the word of the units that change
  around it, which the compaction decodes into ``CLASS_TAG`` + its class
  (``MAX_CLASSES`` at most).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from adelta.diagnostics import Span

# the tag a lazy split's first kernel records beside each pixel: the list
# (edge kernel) it goes to, all axes / x only / y only; with jump classes,
# the word of the units that change around it instead, from which the
# compaction lists the pixel under CLASS_TAG + its class (the index of the
# one unit that changes; the number of units: none) or all axes
EDGE_TAGS = {"all axes": 0, "x only": 1, "y only": 2}
CLASS_TAG = 3
# classes the compaction sorts pixels into: one per bit of an int tag word
# (the unit that changes) and one for none
MAX_CLASSES = 32
# a list entry is y << 16 | x: the widest and tallest image it indexes
MAX_EDGE_LIST_SIDE = 0xFFFF
PARTS = ("whole", "eager", "edges", "classes")
# the C element type of an output plane, per IR type (None: the kernel's real)
_ELEMENT = {"f": None, "i": "int", "b": "uchar"}


@dataclass(frozen=True)
class Argument:
    """One kernel argument: its C ``name`` and type, and the value the
    runtime passes (``role``; with ``key``, the uniform, seed plane or
    output of that name)."""

    name: str
    ctype: str
    role: str
    key: str | None = None
    note: str = ""     # the C comment beside it

    def declaration(self) -> str:
        return f"{self.ctype} {self.name}" + (f" /* {self.note} */" if self.note else "")


def leading_arguments(real: str, uniforms: list[str], seeds: list[str]) -> list[Argument]:
    """Every kernel's first arguments: the image and launch shape and the
    program's inputs."""
    args = [Argument("W", "const int", "W"), Argument("H", "const int", "H"),
            Argument("rows_per_item", "const int", "rows_per_item"),
            Argument("params", f"__global const {real}*", "params"),
            Argument("scales", f"__global const {real}*", "scales"),
            Argument("seed", "const uint", "seed"), Argument("iteration", "const uint", "iteration")]
    args += [Argument(f"u{j}", f"const {real}", "uniform", name, name) for j, name in enumerate(uniforms)]
    args += [Argument(f"seed{j}", f"__global const {real}*", "seed plane", name, name)
             for j, name in enumerate(seeds)]
    return args


def kernel_arguments(part: str, real: str, reduce: bool, uniforms: list[str], seeds: list[str],
                     outputs: list[tuple[str, str]]) -> list[Argument]:
    """The arguments of a kernel of ``part`` (``PARTS``: a whole program, a
    lazy split's first kernel, its edge kernel, the jump classes' kernel),
    in order; ``outputs`` are (name, IR type)."""
    if part not in PARTS:
        raise ValueError(f"kernel part must be one of {PARTS}, not {part!r}")
    args = leading_arguments(real, uniforms, seeds)
    if part == "eager":
        args += [Argument("edge_count", "__global int*", "edge_count", note="[work-item]"),
                 Argument("edge_pixels", "__global int*", "edge_pixels",
                          note="[work-item][pixels per work-item]: y << 16 | x"),
                 Argument("edge_tags", "__global int*", "edge_tags", note="beside edge_pixels: each pixel's list")]
    elif part == "edges":
        args += [Argument("edge_total", "__global const int*", "edge_total", note="[1]: pixels listed"),
                 Argument("edge_pixels", "__global const int*", "edge_list", note="y << 16 | x")]
    elif part == "classes":
        args += [Argument("class_total", "__global const int*", "class_total", note="[1]: vectors listed"),
                 Argument("class_vectors", "__global const int*", "class_vectors",
                          note="class | valid lanes << 8"),
                 Argument("class_pixels", "__global const int*", "class_pixels", note="y << 16 | x, VW a vector")]
    if reduce:
        if part in ("edges", "classes"):
            args.append(Argument("first_group", "const int", "first_group",
                                 note="of this kernel's sums in partial"))
        args.append(Argument("partial", f"__global {real}*", "partial",
                             note=f"[group][{len(outputs)} outputs]"))
    else:
        args += [Argument(f"out{j}", f"__global {_ELEMENT[t] or real}*", "out", name, name)
                 for j, (name, t) in enumerate(outputs)]
    return args


def kernel_declaration(name: str, arguments: list[Argument], local_size: tuple[int, int] | None) -> list[str]:
    """The lines of a kernel's C declaration, up to its body."""
    head = "__kernel" if local_size is None else \
        f"__kernel __attribute__((reqd_work_group_size({local_size[0]}, {local_size[1]}, 1)))"
    lines = [head, f"void {name}("]
    lines += [f"    {a.declaration()}{',' if j + 1 < len(arguments) else ')'}" for j, a in enumerate(arguments)]
    return lines


def bind(arguments: list[Argument], values: dict) -> list:
    """The runtime's argument list: each argument's value by its role, a
    keyed role's value a function of the key (``values['out'](name)``)."""
    return [values[a.role] if a.key is None else values[a.role](a.key) for a in arguments]


# The compaction (``prelude.compact_source``): copies each work-item's
# recorded pixels (the first kernel's edge_* arguments, of the same roles)
# into the edge kernels' lists, and the jump classes' list.
COMPACT_ARGUMENTS = [
    Argument("edge_count", "__global const int*", "edge_count"),
    Argument("edge_pixels", "__global const int*", "edge_pixels"),
    Argument("edge_tags", "__global int*", "edge_tags", note="rewritten: each pixel's list"),
    Argument("capacity", "const int", "capacity", note="pixels per work-item"),
    Argument("items", "const int", "items"),
    Argument("n_classes", "const int", "n_classes"),
    Argument("all_axes", "__global int*", "all_axes"),
    Argument("x_only", "__global int*", "x_only"),
    Argument("y_only", "__global int*", "y_only"),
    Argument("n_all_axes", "__global int*", "n_all_axes"),
    Argument("n_x_only", "__global int*", "n_x_only"),
    Argument("n_y_only", "__global int*", "n_y_only"),
    Argument("class_pixels", "__global int*", "class_pixels"),
    Argument("class_vectors", "__global int*", "class_vectors"),
    Argument("n_class_vectors", "__global int*", "class_total"),
]


def sum_arguments(real: str) -> list[Argument]:
    """The column sums (``prelude.sum_source``) of one or two tables of
    per-group partial sums."""
    return [Argument("a", f"__global const {real}*", "a"), Argument("rows_a", "const int", "rows_a"),
            Argument("cols_a", "const int", "cols_a"),
            Argument("b", f"__global const {real}*", "b"), Argument("rows_b", "const int", "rows_b"),
            Argument("cols_b", "const int", "cols_b"),
            Argument("out", "__global double*", "sums")]


@dataclass
class KernelSource:
    """A generated kernel and everything the runtime needs to launch it."""

    text: str
    name: str
    kind: str                       # 'forward' or 'gradient'
    part: str                       # ``PARTS``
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
    arguments: list[Argument]       # the signature (``kernel_arguments``)
    line_spans: dict[int, Span] = field(default_factory=dict)
    # the lazy split (``LAZY_MODES``): this kernel records the pixels that
    # sample a jump (part ``eager``) and ``edges`` computes their Aδ
    # gradient over the compacted list
    edges: "KernelSource | None" = None
    # where the lazy flag keeps the axes apart, the edge kernels of the
    # pixels whose jumps lie along x only and along y only (their programs
    # ``axis_specialised``), each over its own list (``EDGE_TAGS``)
    axis_edges: list = field(default_factory=list)
    # the kernel of the pixels sorted into jump classes (``n_classes`` of
    # them), a program per class, or None
    class_edges: "KernelSource | None" = None
    n_classes: int = 0

    @property
    def records_edges(self) -> bool:
        return self.part == "eager"

    def source_line(self, line: int) -> str:
        lines = self.text.splitlines()
        return lines[line - 1] if 1 <= line <= len(lines) else ""

