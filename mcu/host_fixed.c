/* Host program of the fixed-point build (tools/mcu_fixed.py, tests/test_fixed.py): the paper
 * preset's coefficients from the header on stdin, then the samples; rfq_step per sample.
 *
 * stdin: int32 n, has_mag, frame (rf_frame), stateful; float64 rate (Hz), gyr_lsb (rad/s),
 * acc_lsb (m/s^2), mag_lsb (uT), tau (s), alpha (negative: None), gap_s, gyr_range_dps,
 * acc_range (m/s^2; inf as a float64 inf); then n rows of 10 int32: dt_us (0: the nominal
 * step of rate), gyr[3], acc[3], mag[3] (raw counts).
 * stdout: n rows of 5 int32: flags, q[4] (Q1.30, sensor -> frame; 0 0 0 0 before
 * initialisation). Exit 2 if rfq_coefficients refuses the parameters. */
#include <stdint.h>
#include <stdio.h>
#include "rotorfusion_q.h"

int main(void)
{
    int32_t head[4], row[10], out[5];
    double par[9];
    rf_params p;
    rfq_scales sc;
    rfq_coef cf;
    rfq_state st;
    if (fread(head, 4, 4, stdin) != 4 || fread(par, 8, 9, stdin) != 9) {
        return 1;
    }
    rf_params_paper(&p);
    p.stateful = head[3];
    p.tau = par[4];
    p.alpha = par[5];
    p.gap_s = par[6];
    p.gyr_range_dps = par[7];
    p.acc_range = par[8];
    sc.gyr_lsb = par[1];
    sc.acc_lsb = par[2];
    sc.mag_lsb = par[3];
    if (rfq_coefficients(&p, &sc, par[0], (rf_frame)head[2], head[1], &cf) != 0) {
        return 2;
    }
    rfq_init(&st);
    for (int32_t i = 0; i < head[0]; i++) {
        if (fread(row, 4, 10, stdin) != 10) {
            return 1;
        }
        if (row[0] > 0) {
            rfq_weights_t w;
            rfq_weights(&cf, (uint32_t)row[0], &w);
            out[0] = rfq_step_dt(&st, &cf, &w, row + 1, row + 4, head[1] ? row + 7 : NULL);
        } else {
            out[0] = rfq_step(&st, &cf, row + 1, row + 4, head[1] ? row + 7 : NULL);
        }
        rfq_output(&st, &cf, out[0], out + 1);
        fwrite(out, 4, 5, stdout);
    }
    return 0;
}
