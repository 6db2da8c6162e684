"""Source text as text: positions, edits and the one literal writer.

Everything that writes into a user's source file (the Shadertoy GLSL
export, ``fitted.adsl``, ``adelta import``) finds its places with
:class:`SourceText` (1-based line and column of a parser span <-> offset
into the text) and writes numbers with :func:`glsl_float`, so that every
output spells a value alike (``0.21``, ``1.0``, ``1.0e-06``).
"""

from adelta.source.literals import format_value, glsl_float, int_text_value
from adelta.source.text import SourceText

__all__ = ["SourceText", "glsl_float", "format_value", "int_text_value"]
