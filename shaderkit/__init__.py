"""shaderkit: the GLSL build core.

::

    sources --preprocess--> Unit (text + OriginMap) --compile--> driver log
                                 |                                   |
                                 +----------- diagnostics <----------+
                                              (file:line:col, include chain)

``preprocess`` is the stable entry point; ``Preprocessor`` keeps a warm scan cache.
"""

from .errors import PreprocessError, ShaderkitError, ShaderSourceError  # noqa: F401
from .preprocess import Limits, Preprocessor, preprocess  # noqa: F401
from .unit import Unit  # noqa: F401

__all__ = ["preprocess", "Preprocessor", "Limits", "Unit", "ShaderkitError",
           "ShaderSourceError", "PreprocessError"]
