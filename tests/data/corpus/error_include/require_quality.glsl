// Two levels down: stop the build when QUALITY is missing.
#ifndef QUALITY
#error QUALITY must be defined (use -D QUALITY=1..3)
#endif
