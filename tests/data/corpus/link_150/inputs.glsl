#pragma once
in vec2 v_color;  // ERROR: link, vec2 input for a vec3 output
