"""The kernel plan: which programs and kernels a program's evaluation runs.

``OpenCLEmitter.emit`` decides, for a program and the emitter's options,
the kernels that exist (``LAZY_MODES``): one kernel of the whole program,
or a lazy split's first kernel (``eager``) and its edge kernels (all
axes; per axis, ``AXIS_SPLIT_MIN_STATEMENTS``; by jump class,
``JUMP_CLASS_MIN_STATEMENTS``), and builds the programs they print: this
is the only module of the emitter that runs program transformations
(``transform.gradient.axis_specialised``, ``transform.jump_classes``).
The writers (``writer``, ``class_writer``) print each kernel;
``emit_source`` gives them all as one text (``adelta compile --emit
opencl``).
"""

from __future__ import annotations

from adelta.emit.opencl.abi import MAX_CLASSES, KernelSource
from adelta.emit.opencl.analysis import lazy_selects
from adelta.emit.opencl.class_writer import ClassKernelWriter
from adelta.emit.opencl.spelling import OpenCLSpelling
from adelta.emit.opencl.writer import KernelWriter
from adelta.ir.ops import Op
from adelta.ir.passes import FORWARD_VALUES
from adelta.ir.program import Program
from adelta.transform.gradient import axis_flags, axis_specialised
from adelta.transform.jump_classes import MAX_UNITS, changed_units, class_program, jump_units

VECTOR_WIDTHS = (4, 8, 16)
STRATEGIES = ("shared", "recompute")
LAZY_MODES = ("split", "block")
# The split's edge kernel recomputes the neighbours' values: when that is
# more than its own work (a ray march's loop at four more sites: 2.2-2.8x
# in the corpus, and a kernel LLVM takes minutes to build), the gradient
# uses lazy blocks instead.  2D corpus shaders: 0.15-0.35.
MAX_RECOMPUTED_SHARE = 1.0
# ... and at most this many recomputed values in all: the silhouettes'
# virtual hits (transform/limb.py) add to a ray march's own work, which
# brought tf_logo_march and siggraph_logo under the share (0.88, 0.91)
# while their edge kernels still recompute the march at four sites (40-48
# thousand values; split, their fitting gradient was 14 MB of OpenCL C
# against 3 MB as lazy blocks).  2D corpus shaders: at most 1,400.
MAX_RECOMPUTED_VALUES = 8000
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


class OpenCLEmitter(OpenCLSpelling):
    """OpenCL C kernels (``emit``) for forward and gradient programs."""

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
        flag = lazy_selects(program, wanted)[0]
        if self.lazy == "split" and flag is not None:
            edges = KernelWriter(self, program, kind, reduce, wanted, part="edges")
            if edges.recomputed_share() <= MAX_RECOMPUTED_SHARE and \
                    edges.recomputed_values() <= MAX_RECOMPUTED_VALUES:
                edge_source = edges.write()
                units, class_edges = self._class_edges(program, kind, reduce, edges, edge_source)
                # (with classes, the general kernel has few pixels left: one is enough)
                axis_edges = [] if class_edges is not None else \
                    self._axis_edges(program, kind, reduce, wanted, edges, edge_source)
                eager, word = (program, None) if class_edges is None else changed_units(program)
                # (per-axis lists: each pixel tagged by the flags of its jumps along x and y)
                axes = axis_flags(program, flag) if axis_edges else None
                source = KernelWriter(self, eager, kind, reduce, wanted, part="eager", axis_tags=axes,
                                      jump_word=word, n_units=len(units)).write()
                source.edges, source.axis_edges = edge_source, axis_edges
                if class_edges is not None:
                    source.class_edges, source.n_classes = class_edges, len(units) + 1
                return source
        return KernelWriter(self, program, kind, reduce, wanted).write()

    def _class_edges(self, program: Program, kind: str, reduce: bool, edges: "KernelWriter",
                     edge_source: KernelSource) -> tuple[list[int], "KernelSource | None"]:
        """(units, the kernel of the pixels sorted into their jump classes)
        where the edge kernel is long enough (``JUMP_CLASS_MIN_STATEMENTS``)
        and the program has 2 to ``MAX_UNITS`` units, each a class of
        the compaction's with the class of none (``abi.MAX_CLASSES``)
        (``class_min_statements`` and 1 unit where a test asks); ([], None)
        otherwise."""
        if not self.jump_classes or edges.statements() < self.class_min_statements or \
                FORWARD_VALUES not in program.meta:
            return [], None
        units = jump_units(program)
        if not (2 if self.class_min_statements else 1) <= len(units) <= min(MAX_UNITS, MAX_CLASSES - 1):
            return [], None
        programs = [class_program(program, units, (u,)) for u in units] + [class_program(program, units, ())]
        source = ClassKernelWriter(self, programs, kind, reduce, [n for n, _ in edge_source.outputs]).write()
        if source.outputs != edge_source.outputs:
            return [], None
        return units, source

    def _axis_edges(self, program: Program, kind: str, reduce: bool, wanted, edges: "KernelWriter",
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
            out.append(KernelWriter(self, one, kind, reduce, [(n, v) for n, v in one.outputs if n in names],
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


