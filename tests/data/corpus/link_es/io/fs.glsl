#pragma once
in vec4 v_height;  // ERROR: link, vec4 input for a float output
