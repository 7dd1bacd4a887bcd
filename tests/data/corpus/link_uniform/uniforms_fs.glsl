#pragma once
uniform vec4 u_tint;  // ERROR: link, the same uniform with another type
