#pragma once
in vec2 v_uv;
in float v_depth;  // ERROR: link, no vertex output v_depth
