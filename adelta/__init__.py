"""adelta: differentiate discontinuous shader programs and fit them to images.

See README.md for the command line and ``adelta.api`` for the Python API.
"""

__version__ = "0.1.0"


def load(path):
    """Load and compile an .adsl (or plain Shadertoy .glsl) file."""
    from adelta.api import Shader
    return Shader.load(path)


def from_source(text, path="<string>"):
    from adelta.api import Shader
    return Shader.from_source(text, path)
