"""``adelta fit FILE TARGET -o OUTDIR``: its handler, for now in
``adelta.fit.command`` beside the library's ``fit()`` (to move here with
its progress printing, signal handling and ``--resume``)."""

from adelta.fit.command import cmd_fit as run

__all__ = ["run"]
