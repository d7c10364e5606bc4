/* The float64 build of the C engine (see _engine_loops.h). */
#define RF_DOUBLE
#define RF_API static __attribute__((unused))
#define ENGINE(name) name##64
#include "rotorfusion.c"
#include "_engine_loops.h"
