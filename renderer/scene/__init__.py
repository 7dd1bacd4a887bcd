"""scene: what a frame shows, decided on the CPU (float64); imports terrain, never GL.

    presets / URL state (urlstate, render_url) --> camera (camera-relative float64)
    settings (overlays, effects -> variant axes + shared_config fields, ubo_blocks)
    camera + tiles --> selection (quadtree by screen-space error, frustum, front to back)
    sun (suncalc port, SPA) --> light direction;  picking: read-back codes -> world point
"""
