/* The loops of the C engine around the generated step (csrc/rotorfusion.c), compiled once per
 * precision and build: _engine64.c (RF_DOUBLE) and _engine32.c, the generic builds, and
 * _engine{64,32}_{default,paper,offline}.c, the builds for the presets' switches (RF_SPEC, as
 * numba's SPEC builds), include rotorfusion.c with RF_API static and then this file, with
 * ENGINE(name) giving each build's names. Only the arithmetic-free plumbing of kernel.run /
 * kernel.update_core is here; the step is the generated one. The specialised builds define
 * only the loops (run, update_raw); _engine.c picks one by rf_spec() of the coefficients. */
#include <stdint.h>
#include <string.h>

#ifndef RF_CLONES
#define RF_CLONES /* _engine_spec.h: the target_clones of a specialised build */
#endif

/* The loop of rf_run below for one case of its per-call constants: with has_mag, var_dt, var_k,
 * diag compile-time constants (rf_run's calls), each copy of the loop has no per-sample test or
 * select of them (numba's LLVM unswitches its loop the same way; GCC's -O2 does not). */
static RF_INLINE void ENGINE(rf_loop)(RF_REAL *state, const RF_REAL *coef, ptrdiff_t n,
                                      const RF_REAL *gyr, const RF_REAL *acc, const RF_REAL *mag,
                                      const RF_REAL *dt, const RF_REAL *k, RF_REAL *out_q,
                                      uint8_t *out_flags, RF_REAL *out_bias, RF_REAL *out_gate,
                                      const int has_mag, const int var_dt, const int var_k,
                                      const int diag)
{
    /* Whole-struct copies, not memcpy into arrays: a memcpy of more than a few words stays a
     * call on the arrays' addresses, which keeps them in memory; a struct assignment lets GCC
     * split them into scalars (SRA), so that the state and the coefficients stay in registers
     * from sample to sample (what numba's stack_copy gets from LLVM). About 5 % of the loop. */
    rf_state stv;
    rf_coef cfv;
    RF_REAL *const st = stv.s;
    const RF_REAL *const cf = cfv.c;
    ptrdiff_t i;
    stv = *(const rf_state *)state;
    cfv = *(const rf_coef *)coef;
    for (i = 0; i < n; i++) {
        const RF_REAL *g = gyr + 3 * i, *a = acc + 3 * i;
        const RF_REAL *m = has_mag ? mag + 3 * i : mag;
        const RF_REAL *kk = var_k ? k + 2 * i : k;
        const int flags = rf_k_step(st, cf, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2],
                                    dt[var_dt ? i : 0], kk[0], kk[1]);
        out_flags[i] = (uint8_t)flags;
        rf_k_write_output(st, cf, flags, out_q + 4 * i, 0);
        if (diag) {
            out_bias[3 * i] = st[RF_S_BX];
            out_bias[3 * i + 1] = st[RF_S_BY];
            out_bias[3 * i + 2] = st[RF_S_BZ];
            out_gate[2 * i] = st[RF_S_GATE_I];
            out_gate[2 * i + 1] = st[RF_S_GATE_H];
        }
    }
    *(rf_state *)state = stv;
}

/* kernel.run: the step over n samples. dt has ndt entries (1: constant), k nk rows (k, kh);
 * mag NULL or with a row per sample (read only when cf[C_HAS_MAG]); out_bias, out_gate NULL to
 * skip them. The state and the coefficients live in local copies during the loop (the caller's
 * arrays are aligned for RF_REAL, all that rf_state / rf_coef need). fuse's cases (a constant
 * time step and weights, the diagnostics kept, with or without magnetometer) get loops of their
 * own; every other case runs the loop that tests its constants at each sample. */
RF_CLONES void ENGINE(rf_run)(RF_REAL *state, const RF_REAL *coef, ptrdiff_t n, const RF_REAL *gyr,
                    const RF_REAL *acc, const RF_REAL *mag, const RF_REAL *dt, ptrdiff_t ndt,
                    const RF_REAL *k, ptrdiff_t nk, RF_REAL *out_q, uint8_t *out_flags,
                    RF_REAL *out_bias, RF_REAL *out_gate)
{
    static const RF_REAL zero[3] = {RF_R(0.0), RF_R(0.0), RF_R(0.0)};
    const int has_mag = coef[RF_C_HAS_MAG] != RF_R(0.0) && mag != NULL;
    const int diag = out_bias != NULL;
    const RF_REAL *const m = has_mag || mag != NULL ? mag : zero;
    if (ndt == 1 && nk == 1 && diag) {
        if (has_mag) {
            ENGINE(rf_loop)(state, coef, n, gyr, acc, m, dt, k, out_q, out_flags, out_bias,
                            out_gate, 1, 0, 0, 1);
        } else {
            ENGINE(rf_loop)(state, coef, n, gyr, acc, m, dt, k, out_q, out_flags, out_bias,
                            out_gate, 0, 0, 0, 1);
        }
    } else {
        ENGINE(rf_loop)(state, coef, n, gyr, acc, m, dt, k, out_q, out_flags, out_bias,
                        out_gate, has_mag, ndt > 1, nk > 1, diag);
    }
}

#ifndef RF_SPEC
/* One step on raw pointers (the per-sample test entry). */
int ENGINE(rf_step_raw)(RF_REAL *st, const RF_REAL *cf, const RF_REAL *g, const RF_REAL *a,
                        const RF_REAL *m, RF_REAL dt, RF_REAL k, RF_REAL kh)
{
    return rf_k_step(st, cf, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2], dt, k, kh);
}

void ENGINE(rf_coefficients_raw)(const rf_params *p, int frame, int has_mag, RF_REAL *out)
{
    rf_coef c;
    rf_coefficients(p, (rf_frame)frame, has_mag, &c);
    memcpy(out, c.c, sizeof c.c);
}

void ENGINE(rf_weights_raw)(const rf_params *p, double dt, RF_REAL *k, RF_REAL *kh)
{
    rf_weights(p, dt, k, kh);
}

/* rf_spec() of a coefficient vector (kernel.spec_of). */
int ENGINE(rf_spec_raw)(const RF_REAL *cf)
{
    rf_coef c;
    memcpy(c.c, cf, sizeof c.c);
    return rf_spec(&c);
}
#endif

#ifdef RF_DOUBLE
/* kernel.update_core on the streaming filter's buffer (B_* layout), with the signature of
 * kernel.update_raw: the C callback of rotorfusion._fastupdate. */
RF_CLONES long long ENGINE(rf_update_raw)(double *buf, double *g, double *a, double *m, long long has_mag)
{
    const long long row = (long long)buf[RF_B_ROW];
    const double *cf = buf + (has_mag ? RF_B_CF_MAG : RF_B_CF_NOMAG);
    int flags;
    if (!has_mag) {
        m = buf + RF_B_NOMAG;
    }
    if (row >= RF_BLOCK) {
        return RF_UPDATE_FULL;
    }
    flags = rf_k_step(buf + RF_B_STATE, cf, g[0], g[1], g[2], a[0], a[1], a[2], m[0], m[1], m[2],
                      buf[RF_B_DT], buf[RF_B_K], buf[RF_B_K + 1]);
    rf_k_write_output(buf + RF_B_STATE, cf, flags, buf + RF_NBUF + 4 * row, 0);
    ((unsigned char *)(buf + RF_B_FLAGS))[0] = (unsigned char)flags;
    buf[RF_B_ROW] = (double)(row + 1);
    return row;
}
#endif
