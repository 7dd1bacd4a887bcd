#pragma once
uniform vec3 u_tint;  // NOTE: vertex declaration
