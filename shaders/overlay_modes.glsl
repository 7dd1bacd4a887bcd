// overlay_modes.glsl: the OVERLAY_MODE axis, its default and its allowed values.
//
// One value for the whole frame (REFERENCE section 6). The geometry pass applies 1-5 and
// treats every other value as 0; compose applies 100-103 and treats every other value as 0.
//   0 none, 1 normals, 2 tile id hash, 3 zoom hash, 4 vertex id hash (flat),
//   5 vertex height sample bytes, 100 decoded normals, 101 steepness, 102 SSAO buffer,
//   103 shadow cascade hash.
//
// Defines read:
//   OVERLAY_MODE  int  default 0  allowed 0, 1, 2, 3, 4, 5, 100, 101, 102, 103
// Includes: none.
#pragma once

#ifndef OVERLAY_MODE
#define OVERLAY_MODE 0
#endif
#if !(OVERLAY_MODE >= 0 && OVERLAY_MODE <= 5) && !(OVERLAY_MODE >= 100 && OVERLAY_MODE <= 103)
#error OVERLAY_MODE must be one of 0, 1, 2, 3, 4, 5, 100, 101, 102, 103
#endif
