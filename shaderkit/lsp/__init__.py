"""A GLSL language server on the build core (``shaderkit lsp``): ``server.py`` (pygls, LSP),
``workspace.py`` (buffers over the disk, the manifest, one analysis per edit, the warm-up;
``compile_round.py`` one analysis's compiles, ``findings.py`` what they found),
``navigation.py`` (includes, macro definitions, hovers), ``graph.py`` (the include graph:
references, the programs that reach a file), ``branches.py`` (which branch of an ``#if`` each
variant set takes)."""
