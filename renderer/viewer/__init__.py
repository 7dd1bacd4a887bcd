"""The desktop viewer (``cli.py view``): a glfw window over the deferred pipeline of ``render``.

The top layer of the renderer (above ``render``): ``app`` (window, loop, hotkeys), ``controls``
(the float64 camera controller), ``state`` (panel, effect sets, sun time), ``hud`` (text
overlay), ``script`` (timed input for ``--script``), ``watch`` (shader files on disk).
"""
