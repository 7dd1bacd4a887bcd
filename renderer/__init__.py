"""shaderkit.renderer: the moderngl deferred terrain renderer.  Imports nothing (no GL at import).

Layers, lowest first; a layer imports only those above it in this list::

    errors      the renderer's errors (one hierarchy with the toolchain's)
    terrain/    DEMs and tile sources -> TileData; numpy only, never moderngl
    scene/      camera, presets, selection, sun, URL state, settings; CPU float64
    gpu/        context, G-buffers, passes, program cache, uniforms, pipeline, profiler
    reload/     hot-reload clients: served bundle -> programs in the ProgramCache
    render      the render job: settings + scene -> PNG (contact_sheet: attribution, sheets)

    reference/  ground truth and CPU models of the encodings (tests and benchmarks only)
"""
