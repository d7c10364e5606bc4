/* The float32 build of the C engine (see _engine_loops.h). */
#define RF_API static __attribute__((unused))
#define ENGINE(name) name##32
#include "rotorfusion.c"
#include "_engine_loops.h"
