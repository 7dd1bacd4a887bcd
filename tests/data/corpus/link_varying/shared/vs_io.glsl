#pragma once
out vec3 v_normal;  // NOTE: the vertex side of the mismatch
