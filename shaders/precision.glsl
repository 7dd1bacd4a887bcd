// precision.glsl: default precisions, one place for every stage.
//
// GLSL ES has no default precision for float in fragment shaders and none for the
// integer and array samplers in any stage, so ES needs these statements; desktop GLSL
// ignores precision, hence the GL_ES guard (decided by the preprocessor per target).
// Include it first, before any declaration.
//
// Defines read: none (GL_ES comes from the target).
// Includes: none.
#pragma once

#ifdef GL_ES
precision highp float;
precision highp int;
precision highp sampler2D;
precision highp usampler2D;
#endif
