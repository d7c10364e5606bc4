/* rotorfusion: the generated csrc/rotorfusion.c, float build, FilterParams() or (RF_PAPER)
 * FilterParams.paper(); output ENU (BROAD's frame is handled on the host). Built generic or
 * for the preset's switches (-DRF_SPEC=RF_SPEC_PAPER / RF_SPEC_DEFAULT), which the set-up
 * checks against the coefficients (rf_spec). */
#include "rotorfusion.h"
static rf_state st;
static rf_coef cf;
static RF_REAL k, kh, dt;
static RF_REAL g[3], a[3], m[3];
static int flags;
void filt_init(float rate)
{
    rf_params p;
#ifdef RF_PAPER
    rf_params_paper(&p);
    p.tau = 2.0;
#else
    rf_params_default(&p);
#endif
    rf_coefficients(&p, RF_FRAME_ENU, 1, &cf);
#ifdef RF_SPEC
    if (rf_spec(&cf) != RF_SPEC) {
        __builtin_trap(); /* a build for other switches than these coefficients. */
    }
#endif
    dt = 1.0f / rate;
    rf_weights(&p, (double)dt, &k, &kh);
    rf_init(&st);
}
void filt_input(const float gi[3], const float ai[3], const float mi[3])
{
    for (int i = 0; i < 3; i++) {
        g[i] = gi[i];
        a[i] = ai[i];
        m[i] = mi[i];
    }
}
void filt_update(void) { flags = rf_step(&st, &cf, g, a, m, dt, k, kh); }
void filt_output(float q[4]) { rf_output(&st, &cf, flags, q); }
