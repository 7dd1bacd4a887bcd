"""The desktop viewer (``cli.py view``): a glfw window over the deferred pipeline of ``render``.

The top layer of the renderer (above ``render``): ``app`` (``Viewer``, ``view``, its options),
assembled from ``window`` (glfw window, GL objects, key / mouse callbacks), ``inputs`` (gestures,
hotkeys, scripted events), ``reloading`` (shader edits swapped at a frame boundary),
``manifest_live`` (programs.toml edits adopted at a frame boundary), ``frame`` (draw and
present with the overlay), ``exports`` (screenshots, URL state, report) and ``loop``
(the loop, signals, shut-down); below them ``controls`` (the float64 camera controller),
``state`` (panel rows, effect sets, sun time), ``panel_ui`` (the panel as an imgui window) and
``imgui_gl`` (imgui's draw data on moderngl), ``hud`` (text overlay), ``script`` (timed input for
``--script``), ``watch`` (shader files on disk).
"""
