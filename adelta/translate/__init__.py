"""Source-to-source translations between ``.adsl`` and Shadertoy GLSL.

- :mod:`adelta.translate.glsl_export`: Shadertoy GLSL from an ``.adsl``
  shader (``adelta compile --emit glsl``, ``fitted.glsl``, the GL backend);
- :mod:`adelta.translate.fitted`: ``fitted.adsl``, the source with fitted
  values;
- :mod:`adelta.translate.glsl_import`: ``adelta import``, Shadertoy GLSL to
  ``.adsl``;
- :mod:`adelta.translate.values`: the one rule for writing values into an
  initialiser.

All of them edit the user's own text through :mod:`adelta.source`, so
that layout, comments and names come out as the user wrote them.
"""
