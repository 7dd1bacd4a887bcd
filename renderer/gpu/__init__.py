"""gpu: the deferred frame on a moderngl context (REFERENCE.md section 3).

    gl_context (the context, raw GL) --> gbuffer / compact_gbuffer (render targets)
    program_cache (variants compiled lazily, stable handles) + uniforms (std140 UBOs)
    passes_geometry (tiles) --> shadows / shadowing (cascades, heightmap) --> ssao --> pipeline
    profiler: the original's timers over the pipeline
"""
