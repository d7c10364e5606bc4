/* The float32 build of the C engine for the switches of FilterParams()
 * (RF_SPEC_DEFAULT: the switches are compile-time constants; see _engine_loops.h). */
#define RF_API static __attribute__((unused))
#define RF_SPEC RF_SPEC_DEFAULT
#define ENGINE(name) name##32_default
#include "rotorfusion.h"
#include "_engine_spec.h"
#include "rotorfusion.c"
#include "_engine_loops.h"
