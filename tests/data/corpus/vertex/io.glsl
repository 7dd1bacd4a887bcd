#pragma once
layout(location = 0) in vec3 position;
out float v_height;
