#pragma once
out vec3 v_color;  // NOTE: vertex declaration
