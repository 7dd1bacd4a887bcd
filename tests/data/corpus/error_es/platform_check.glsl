/* Refuse ES builds:
   the desktop path is the only one written. */
#if defined(GL_ES)
#error this shader needs desktop GL
#endif
