/* The float64 build of the C engine for the switches of FilterParams.offline_default()
 * (RF_SPEC_OFFLINE: the switches are compile-time constants; see _engine_loops.h). */
#define RF_DOUBLE
#define RF_API static __attribute__((unused))
#define RF_SPEC RF_SPEC_OFFLINE
#define ENGINE(name) name##64_offline
#include "rotorfusion.h"
#include "_engine_spec.h"
#if RF_SPEC_OFFLINE != RF_SPEC_DEFAULT && RF_SPEC_OFFLINE != RF_SPEC_PAPER
#include "rotorfusion.c"
#include "_engine_loops.h"
#endif
