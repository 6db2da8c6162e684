"""``adelta info FILE [--json] [--size WxH]``: the parameters, whether each
is a Dirac parameter, and (with ``--size``) whether the image grid samples
its discontinuities at the file's values."""

from __future__ import annotations

import json
import sys

from adelta.cli.common import load_shader

__all__ = ["run"]


def run(args) -> int:
    shader = load_shader(args.file)
    rows = shader.info()
    _warn_initial_values_outside_ranges(shader)
    if args.size is not None:
        from adelta.api import parse_size
        _add_sampled(shader, rows, parse_size(args.size))
    if args.json:
        print(json.dumps({"params": rows}, indent=2))
        return 0
    if not rows:
        print(f"{args.file}: no parameters")
        return 0
    sampled = args.size is not None
    print(f"{'name':<16} {'type':<10} {'dirac':<6} " + (f"{'sampled':<8} " if sampled else "")
          + f"{'range':<18} {'init in':<18} init")
    for r in rows:
        rng = f"[{r['range'][0]:g}, {r['range'][1]:g}]" if r["range"] else "unbounded"
        restart = f"[{r['init_range'][0]:g}, {r['init_range'][1]:g}]" if r["init_range"] else "-"
        init = json.dumps(r["init"])
        if len(init) > 40:
            init = init[:37] + "..."
        column = ""
        if sampled:
            column = f"{ {True: 'yes', False: 'no', None: '-'}[r['sampled']]:<8} "
        print(f"{r['name']:<16} {r['type']:<10} {'yes' if r['dirac'] else 'no':<6} {column}{rng:<18} {restart:<18} {init}")
    return 0


def _add_sampled(shader, rows, size):
    """``rows`` (``Shader.info()``) gain "sampled": true when the image grid
    samples the discontinuities of every random-variable component of the
    parameter at the file's values, false when not, null for a parameter
    with none (not Dirac, or ray-marched); ``adelta.sampling``."""
    from adelta.sampling import sampled_components
    found = sampled_components(shader, size, shader.values(None))
    for r in rows:
        off = shader.layout.offsets[r["name"]]
        mine = [found[i] for i in range(off, off + shader.layout.by_name[r["name"]].size) if i in found]
        r["sampled"] = all(mine) if mine else None


def _warn_initial_values_outside_ranges(shader):
    from adelta.diagnostics import Diagnostic
    for p in shader.params:
        outside = p.outside_range()
        if outside:
            name, value = outside[0]
            more = f" (and {len(outside) - 1} more components)" if len(outside) > 1 else ""
            print(Diagnostic(p.init_span, f"the initial value of '{p.name}' is outside its range: "
                                          f"{name} = {value!r} is not in [{p.lo!r}, {p.hi!r}]{more}",
                             severity="warning").format(), file=sys.stderr)
