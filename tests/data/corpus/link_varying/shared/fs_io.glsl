#ifndef FS_IO
#define FS_IO
/* The fragment side:
   declared as vec4 */
in vec4 v_normal;  // ERROR: link, vec4 input for a vec3 output
#endif
