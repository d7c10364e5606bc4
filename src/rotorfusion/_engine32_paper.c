/* The float32 build of the C engine for the switches of FilterParams.paper()
 * (RF_SPEC_PAPER: the switches are compile-time constants; see _engine_loops.h). */
#define RF_API static __attribute__((unused))
#define RF_SPEC RF_SPEC_PAPER
#define ENGINE(name) name##32_paper
#include "rotorfusion.h"
#include "_engine_spec.h"
#if RF_SPEC_PAPER != RF_SPEC_DEFAULT
#include "rotorfusion.c"
#include "_engine_loops.h"
#endif
