"""A GLSL language server on the build core (``shaderkit lsp``): ``server.py`` (pygls, LSP),
``workspace.py`` (buffers over the disk, the manifest, one analysis per edit), ``navigation.py``
(includes, macro definitions, hovers)."""
