"""The kernel writer: one OpenCL C kernel from one IR program.

``KernelWriter`` prints a whole program's kernel, or one of a lazy split's
(``part``: ``eager``, the AD side and the list of edge pixels; ``edges``,
the Aδ side at the listed pixels; ``class``, a jump class's program as one
case of ``class_writer.ClassKernelWriter``'s kernel).  It schedules the
program by the analyses of ``analysis`` (value classes, the sites each
value is needed at), spells each value through the emitter
(``spelling.OpenCLSpelling``), starts the kernel with the prelude
(``prelude.helper_source``) and declares it with the ABI's arguments
(``abi.kernel_arguments``).  It builds no program: the plan
(``plan.OpenCLEmitter``) gives it the programs and decisions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from adelta.emit.clike import SourceWriter
from adelta.emit.opencl.abi import EDGE_TAGS, KernelSource, kernel_arguments, kernel_declaration
from adelta.emit.opencl.analysis import CENTRE, INVARIANT, LANE, demanded_sites, gathered_classes, lazy_selects, \
    lazy_sides, operand_site, place_of, sharing_possible, value_classes
from adelta.emit.opencl.prelude import helper_source
from adelta.emit.opencl.spelling import splice, vconvert, vselect
from adelta.ir.ops import LEAVES, NEIGHBOURS, NEIGHBOUR_NAMES, Op
from adelta.ir.program import Program, const_attr_value

if TYPE_CHECKING:
    from adelta.emit.opencl.plan import OpenCLEmitter


@dataclass
class _Place:
    """Where a block of values is computed: the pixel offset the values'
    names refer to and the pixel index expressions there."""

    site: tuple[int, int] | None
    px: str          # int vector: pixel x index of each lane
    py: str          # int: pixel y index of the row


class KernelWriter:
    """Writes one kernel; holds the analysis of the program it prints.

    ``part`` is ``whole`` (the program's outputs), or one of the two
    kernels of a lazy split: ``eager`` (the AD side of the lazy outputs
    and the other outputs, and the list of pixels whose flag is set) and
    ``edges`` (the Aδ side of the lazy outputs at those pixels, one pixel
    a lane, gathered from the list), or ``class`` (a jump class's program,
    whose outputs are that Aδ side, gathered likewise: one case of
    ``class_writer.ClassKernelWriter``'s kernel, its names prefixed with ``prefix``).
    An eager kernel given ``jump_word`` (``jump_classes.changed_units``,
    over ``n_units`` units) tags its pixels with that word (the
    compaction sorts them into jump classes by it)."""

    def __init__(self, emitter: "OpenCLEmitter", program: Program, kind: str, reduce: bool,
                 wanted: list[tuple[str, int]], part: str = "whole", axis_tags: tuple[int, int] | None = None,
                 jump_word: int | None = None, n_units: int = 0, prefix: str = ""):
        self.em = emitter
        # (eager) the flags of jumps along x and along y (``gradient.axis_flags``), by which each pixel is
        # tagged for the per-axis edge lists, or None
        self.axis_tags = axis_tags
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

    def recomputed_values(self) -> int:
        """Values computed at a neighbouring offset."""
        return sum(1 for _, site in self.emitted() if site is not None and site != CENTRE)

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
        others = [v for _, v in self.wanted if v not in outs] + \
            ([self.split_flag] if self.split_flag is not None else [])
        eager, adelta_side = lazy_sides(prog, flag, outs, others)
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
            return splice(type_name, [(vector, list(range(1, self.vw)) + [last])])
        return splice(type_name, [(vector, [0] + list(range(last)))])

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
        values and its outputs (a case of ``class_writer.ClassKernelWriter``)."""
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
        axes = self.axis_tags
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

    def arguments(self) -> list:
        """The kernel's arguments (``abi.kernel_arguments``)."""
        return kernel_arguments(self.part, self.real, self.reduce, self.uniforms, self.seeds, self.outputs())

    def outputs(self) -> list[tuple[str, str]]:
        return [(n, self.program.instrs[v].type) for n, v in self.wanted]

    def write(self) -> KernelSource:
        self.w.lines_from(self._header())
        self.w.lines_from(helper_source(self.em.fp64, self.vw, self.margin, self.part))
        self.w.line("")
        args = self.arguments()
        for line in kernel_declaration(self.kernel_name(), args, self.local_size):
            self.w.line(line)
        with self.w.block("{"):
            self.write_body()
        return KernelSource(
            text=self.w.text(), name=self.kernel_name(), kind=self.kind, part=self.part, reduce=self.reduce,
            fp64=self.em.fp64, vector_width=self.vw, pixels_per_item=self.vw - 2 * self.margin,
            local_size=self.local_size, strategy=self.strategy,
            n_params=self._leaf_count(Op.PARAM), n_scales=self._leaf_count(Op.SCALE),
            uniforms=list(self.uniforms), seeds=list(self.seeds), outputs=self.outputs(), arguments=args,
            line_spans=dict(self.w.line_spans))

    def _header(self) -> str:
        where = source_names(self.program)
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


def source_names(program: Program) -> str:
    """The .adsl files behind a program, for a kernel's first line."""
    sources = sorted({s.path for s in program.spans if s.line > 0})
    return ", ".join(p.rsplit("/", 1)[-1] for p in sources) or "an IR program"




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
