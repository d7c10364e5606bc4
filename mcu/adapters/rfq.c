/* rotorfusion's fixed-point build (csrc/fixed/rotorfusion_q.c): FilterParams.paper(tau=2),
 * raw int16 counts of an IMU at +-2000 deg/s, +-16 g, +-4900 uT (the scales of
 * tools/mcu_fixed.py), output ENU in Q1.30. Built with -DHARNESS_FIXED. */
#include "rotorfusion_q.h"
static rfq_state st;
static rfq_coef cf;
static int32_t g[3], a[3], m[3];
static int flags;
void filt_init(float rate)
{
    rf_params p;
    rfq_scales sc;
    rf_params_paper(&p);
    p.tau = 2.0;
    sc.gyr_lsb = RFQ_GYR_FS_DPS / 32768.0 * (3.14159265358979323846 / 180.0);
    sc.acc_lsb = RFQ_ACC_FS_G * 9.80665 / 32768.0;
    sc.mag_lsb = RFQ_MAG_FS_UT / 32768.0;
    if (rfq_coefficients(&p, &sc, (double)rate, RF_FRAME_ENU, 1, &cf) != 0) {
        __builtin_trap();
    }
    rfq_init(&st);
}
void filt_input(const int32_t gi[3], const int32_t ai[3], const int32_t mi[3])
{
    for (int i = 0; i < 3; i++) {
        g[i] = gi[i];
        a[i] = ai[i];
        m[i] = mi[i];
    }
}
void filt_update(void) { flags = rfq_step(&st, &cf, g, a, m); }
void filt_output(int32_t q[4]) { rfq_output(&st, &cf, flags, q); }
