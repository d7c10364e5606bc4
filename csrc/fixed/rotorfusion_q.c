/* rotorfusion_q.c: the paper preset of rotorfusion in fixed point (see rotorfusion_q.h and
 * docs/fixed-point.md). Hand-written after rf_k_step of the generated csrc/rotorfusion.c,
 * branch for branch for the paper preset's switches; the comments name the float build's
 * lines they follow. Q formats (value = integer * 2^-F, "QI.F"):
 *
 *   quaternions q, p, r, s, frame rotors   Q1.30 int32   |.| <= ~1.003 (the fast inverse
 *                                                          square root's 1.75e-3 included)
 *   gyro half-angle h = w dt / 2           Q1.30 int64   checked |h| < 1 before use
 *   acc A                                  Q11.20 int32  |A| < 1024 m/s^2
 *   mag M                                  Q15.16 int32  |M| < 16384 uT
 *   |A|^2, |M|^2 and their references      Q22.40, Q30.32 int64
 *   A x M (TRIAD)                          Q.36 int64    then normalised to 30 bits
 *   A x v (v: a unit vector, Q1.30)        Q.50 int64    then normalised to 30 bits
 *   unit a, c, n of the DCM                Q1.30 int32
 *   D of the DCM rotor (eq. 9)             Q2.30 int64   in [~1, 4.02]
 *   weights k, 1 - k                       Q1.30 int32   [0, 1]
 *   timers                                 uint32 us     saturating
 *
 * Products are 32x32 -> 64 bits (SMULL/UMULL on a Cortex-M3, __aeabi_lmul on a Cortex-M0+),
 * then shifted back with rounding (half up). */
#include "rotorfusion_q.h"

#include <float.h>

#define RFQ_MAGIC 0x5F3759DF          /* RF_QUAKE_MAGIC */
#define RFQ_RESET_US 2000000u         /* RF_REFERENCE_RESET_S, us */
#define RFQ_NEWTON_BAND (RFQ_ONE / 16) /* RF_RENORM_NEWTON 0.0625, Q1.30 */
#define RFQ_QA 20                     /* fraction bits of acc */
#define RFQ_QM 16                     /* fraction bits of mag */

#ifndef RFQ_INLINE
#if defined(__GNUC__)
#define RFQ_INLINE inline __attribute__((always_inline))
#else
#define RFQ_INLINE inline
#endif
#endif

//------------------------------------------------------------------------------
// Integer helpers

/* Bits of x (0 for 0): 32 - clz(x). Portable (the Cortex-M0+ has no CLZ); GCC's builtin
 * where the core has the instruction. Both give the same numbers. */
static RFQ_INLINE int bitlen32(uint32_t x)
{
#if defined(__GNUC__) && defined(__ARM_FEATURE_CLZ)
    return x ? 32 - __builtin_clz(x) : 0;
#else
    int n = 0;
    if (x >= 0x10000u) {
        n += 16;
        x >>= 16;
    }
    if (x >= 0x100u) {
        n += 8;
        x >>= 8;
    }
    if (x >= 0x10u) {
        n += 4;
        x >>= 4;
    }
    if (x >= 0x4u) {
        n += 2;
        x >>= 2;
    }
    if (x >= 0x2u) {
        n += 1;
        x >>= 1;
    }
    return n + (int)x;
#endif
}

static RFQ_INLINE int bitlen64(uint64_t x)
{
    const uint32_t hi = (uint32_t)(x >> 32);
    return hi ? 32 + bitlen32(hi) : bitlen32((uint32_t)x);
}

/* 32 x 32 -> 64 */
static RFQ_INLINE int64_t mul(int32_t a, int32_t b) { return (int64_t)a * (int64_t)b; }

/* v / 2^s rounded (half up), s >= 1 */
static RFQ_INLINE int64_t rsh(int64_t v, int s) { return (v + ((int64_t)1 << (s - 1))) >> s; }

/* v * 2^s, rounded when s < 0 */
static RFQ_INLINE int64_t shl(int64_t v, int s)
{
    return s >= 0 ? (int64_t)((uint64_t)v << s) : rsh(v, -s);
}

/* Q1.30 product */
static RFQ_INLINE int32_t mulq(int32_t a, int32_t b) { return (int32_t)rsh(mul(a, b), 30); }

/* v * m * 2^-sh (|v| < 2^32, 0 < m < 2^31) */
static RFQ_INLINE int32_t apply(int64_t v, int32_t m, int sh)
{
    return (int32_t)shl(v * (int64_t)m, -sh);
}

/* 1/sqrt(x) for x = X * 2^-F > 0 (a normal float32), as rf_k_fast_inv_sqrt_quake computes it:
 * the seed from the bits of (float)x (rounded to nearest even, as the cast) and the magic,
 * then one Newton step y (1.5 - x y^2 / 2) (the float build's in its precision, here to
 * ~2^-29). Returns m and *e with 1/sqrt(x) ~ m * 2^*e, m in [2^28, 2^31). */
static RFQ_INLINE int32_t isqrt_quake(uint64_t X, int F, int *e)
{
    const int len = bitlen64(X);
    int ex = len - 1 - F; /* x in [2^ex, 2^(ex+1)) */
    uint32_t mant;        /* the 24-bit significand of (float)x */
    uint32_t xn;          /* x = xn * 2^(ex - 30), 31 bits */
    if (len <= 24) {
        mant = (uint32_t)X << (24 - len);
    } else {
        const int r = len - 24;
        const uint64_t rem = X & (((uint64_t)1 << r) - 1u);
        const uint64_t half = (uint64_t)1 << (r - 1);
        mant = (uint32_t)(X >> r);
        if (rem > half || (rem == half && (mant & 1u))) {
            mant++;
        }
    }
    if (mant == (1u << 24)) {
        mant >>= 1;
        ex++;
    }
    xn = len <= 31 ? (uint32_t)X << (31 - len) : (uint32_t)(X >> (len - 31));
    {
        const int32_t bits = (int32_t)(((uint32_t)(ex + 127) << 23) | (mant & 0x7FFFFFu));
        const int32_t i = RFQ_MAGIC - (bits >> 1);
        const int ey = (int)(i >> 23) - 127;
        const uint32_t ym = ((uint32_t)i & 0x7FFFFFu) | 0x800000u; /* y0 = ym 2^(ey - 23) */
        const uint64_t u = ((uint64_t)xn * ym) >> 24;              /* x y0 = u 2^(ex+ey-29) */
        const uint64_t t = u * ym;                      /* x y0^2 = t 2^(ex + 2 ey - 52) */
        const int s = ex + 2 * ey - 22;                 /* to Q1.30 */
        const int64_t t30 = shl((int64_t)t, s);
        const int64_t n31 = 3 * (int64_t)RFQ_ONE - t30; /* (1.5 - x y0^2 / 2), Q1.31 */
        *e = ey - 28;
        return (int32_t)(((int64_t)ym * n31 + ((int64_t)1 << 25)) >> 26);
    }
}

/* Hamilton product, Q1.30 (rf_k_qmul) */
static RFQ_INLINE void qmul(int32_t aw, int32_t ax, int32_t ay, int32_t az, int32_t bw,
                            int32_t bx, int32_t by, int32_t bz, int32_t out[4])
{
    out[0] = (int32_t)rsh(mul(aw, bw) - mul(ax, bx) - mul(ay, by) - mul(az, bz), 30);
    out[1] = (int32_t)rsh(mul(aw, bx) + mul(ax, bw) + mul(ay, bz) - mul(az, by), 30);
    out[2] = (int32_t)rsh(mul(aw, by) - mul(ax, bz) + mul(ay, bw) + mul(az, bx), 30);
    out[3] = (int32_t)rsh(mul(aw, bz) + mul(ax, by) - mul(ay, bx) + mul(az, bw), 30);
}

static RFQ_INLINE int64_t sq3(const int32_t v[3])
{
    return mul(v[0], v[0]) + mul(v[1], v[1]) + mul(v[2], v[2]);
}

static RFQ_INLINE uint64_t mag64(int64_t v) { return v < 0 ? (uint64_t)(-v) : (uint64_t)v; }

/* a1 * a2 * 2^ea > b1 * b2 for a1, a2, b1, b2 > 0 (< 2^63), to ~2^-29: the top 31 bits */
static int gt_product(uint64_t a1, uint64_t a2, int ea, uint64_t b1, uint64_t b2)
{
    const int la1 = bitlen64(a1), la2 = bitlen64(a2), lb1 = bitlen64(b1), lb2 = bitlen64(b2);
    const uint64_t pa = (uint64_t)(uint32_t)shl((int64_t)a1, 31 - la1)
                        * (uint32_t)shl((int64_t)a2, 31 - la2);
    const uint64_t pb = (uint64_t)(uint32_t)shl((int64_t)b1, 31 - lb1)
                        * (uint32_t)shl((int64_t)b2, 31 - lb2);
    /* a = pa 2^(la1 + la2 - 62 + ea), b = pb 2^(lb1 + lb2 - 62); pa, pb in [2^60, 2^62) */
    const int da = la1 + la2 + ea + bitlen64(pa), db = lb1 + lb2 + bitlen64(pb);
    if (da != db) {
        return da > db;
    }
    return (pa << (62 - bitlen64(pa))) > (pb << (62 - bitlen64(pb)));
}

//------------------------------------------------------------------------------
// The measured rotor (csrc/rotorfusion.c rf_k_dcm_rotor, rf_k_triad_rotor)

/* Eqs. (6)-(10): the rotor of R = [n c a] (unit vectors, Q1.30), from the largest D. */
static RFQ_INLINE void dcm_rotor(const int32_t n[3], const int32_t c[3], const int32_t a[3],
                                 int32_t s[4])
{
    const int64_t one = RFQ_ONE;
    const int64_t d0 = one + n[0] + c[1] + a[2];
    const int64_t d1 = one + n[0] - c[1] - a[2];
    const int64_t d2 = one - n[0] + c[1] - a[2];
    const int64_t d3 = one - n[0] - c[1] + a[2];
    int e;
    int32_t m;
    int sh;
    if (d0 >= d1 && d0 >= d2 && d0 >= d3) {
        m = isqrt_quake((uint64_t)d0, 30, &e); /* k = m 2^(e-1) */
        sh = 1 - e;
        s[0] = apply(d0, m, sh);
        s[1] = apply((int64_t)a[1] - c[2], m, sh);
        s[2] = apply((int64_t)n[2] - a[0], m, sh);
        s[3] = apply((int64_t)c[0] - n[1], m, sh);
    } else if (d1 >= d2 && d1 >= d3) {
        m = isqrt_quake((uint64_t)d1, 30, &e);
        sh = 1 - e;
        s[0] = apply((int64_t)a[1] - c[2], m, sh);
        s[1] = apply(d1, m, sh);
        s[2] = apply((int64_t)c[0] + n[1], m, sh);
        s[3] = apply((int64_t)a[0] + n[2], m, sh);
    } else if (d2 >= d3) {
        m = isqrt_quake((uint64_t)d2, 30, &e);
        sh = 1 - e;
        s[0] = apply((int64_t)n[2] - a[0], m, sh);
        s[1] = apply((int64_t)c[0] + n[1], m, sh);
        s[2] = apply(d2, m, sh);
        s[3] = apply((int64_t)a[1] + c[2], m, sh);
    } else {
        m = isqrt_quake((uint64_t)d3, 30, &e);
        sh = 1 - e;
        s[0] = apply((int64_t)c[0] - n[1], m, sh);
        s[1] = apply((int64_t)a[0] + n[2], m, sh);
        s[2] = apply((int64_t)a[1] + c[2], m, sh);
        s[3] = apply(d3, m, sh);
    }
}

/* Eqs. (5)-(10): TRIAD with acc A (Q11.20) primary and v (fv fraction bits) secondary, the
 * sensor-to-NWU rotor s (Q1.30). 0 (s untouched) when A = 0 or v is parallel to A:
 * |A x v|^2 <= 1e-12 |A|^2 |v|^2, as the float build (its float32-range guard cannot fail
 * within the ranges of the Q formats). */
static int triad(const int32_t A[3], const int32_t v[3], int fv, int32_t s[4])
{
    const int64_t c0 = mul(A[1], v[2]) - mul(A[2], v[1]); /* Q(20 + fv) */
    const int64_t c1 = mul(A[2], v[0]) - mul(A[0], v[2]);
    const int64_t c2 = mul(A[0], v[1]) - mul(A[1], v[0]);
    uint64_t top = mag64(c0);
    int32_t cs[3], a[3], c[3], n[3];
    int sh, fc, e;
    int32_t m;
    int64_t na, nc;
    if (mag64(c1) > top) {
        top = mag64(c1);
    }
    if (mag64(c2) > top) {
        top = mag64(c2);
    }
    if (top == 0u) {
        return 0; /* parallel, or A or v zero */
    }
    sh = bitlen64(top) - 30; /* c to at most 30 bits: |cs| <= 2^30 */
    cs[0] = (int32_t)shl(c0, -sh);
    cs[1] = (int32_t)shl(c1, -sh);
    cs[2] = (int32_t)shl(c2, -sh);
    fc = RFQ_QA + fv - sh;
    na = sq3(A);
    nc = sq3(cs);
    /* nc 2^(2 sh) > 1e-12 na nv, i.e. nc 2^(2 sh) 1e12 > na nv (1e12 = 1953125000 2^9) */
    if (!gt_product((uint64_t)nc, 1953125000u, 2 * sh + 9, (uint64_t)na, (uint64_t)sq3(v))) {
        return 0;
    }
    m = isqrt_quake((uint64_t)na, 2 * RFQ_QA, &e);
    a[0] = apply(A[0], m, RFQ_QA - 30 - e);
    a[1] = apply(A[1], m, RFQ_QA - 30 - e);
    a[2] = apply(A[2], m, RFQ_QA - 30 - e);
    m = isqrt_quake((uint64_t)nc, 2 * fc, &e);
    c[0] = apply(cs[0], m, fc - 30 - e);
    c[1] = apply(cs[1], m, fc - 30 - e);
    c[2] = apply(cs[2], m, fc - 30 - e);
    n[0] = (int32_t)rsh(mul(c[1], a[2]) - mul(c[2], a[1]), 30);
    n[1] = (int32_t)rsh(mul(c[2], a[0]) - mul(c[0], a[2]), 30);
    n[2] = (int32_t)rsh(mul(c[0], a[1]) - mul(c[1], a[0]), 30);
    dcm_rotor(n, c, a, s);
    return 1;
}

static RFQ_INLINE uint32_t add_sat(uint32_t a, uint32_t b)
{
    return a > UINT32_MAX - b ? UINT32_MAX : a + b;
}

static RFQ_INLINE int out_of(const int32_t v[3], int32_t range)
{
    return v[0] >= range || v[0] <= -range || v[1] >= range || v[1] <= -range || v[2] >= range
           || v[2] <= -range;
}

//------------------------------------------------------------------------------
// The step (rf_k_step, paper preset)

int rfq_step_dt(rfq_state *st, const rfq_coef *cf, const rfq_weights_t *w,
                const int32_t gyr[3], const int32_t acc[3], const int32_t mag[3])
{
    static const int32_t north_x[3] = {RFQ_ONE, 0, 0}, north_y[3] = {0, RFQ_ONE, 0};
    int flags = 0;
    int32_t q[4];
    int init = st->init;
    int32_t A[3], M[3] = {0, 0, 0}, s[4] = {RFQ_ONE, 0, 0, 0};
    int64_t na, nm = 0;
    int acc_ok, mag_ok, ok = 0;
    q[0] = st->q[0];
    q[1] = st->q[1];
    q[2] = st->q[2];
    q[3] = st->q[3];
    if (init && w->dt_us > cf->gap_us) { /* a gap: start again (never in the paper preset) */
        init = 0;
        st->init = 0;
        flags |= RF_FLAG_GAP;
    }
    /* (a non-finite gyro reading cannot occur in integers) */
    if (out_of(gyr, cf->gyr_range)) {
        flags |= RF_FLAG_SATURATED;
    }
    if (init) {
        /* h = w dt / 2; a rotation of 2 rad or more in one step is refused */
        const int64_t hx = rsh((int64_t)gyr[0] * w->hm, w->hs);
        const int64_t hy = rsh((int64_t)gyr[1] * w->hm, w->hs);
        const int64_t hz = rsh((int64_t)gyr[2] * w->hm, w->hs);
        int64_t h2;
        if (mag64(hx) >= RFQ_ONE || mag64(hy) >= RFQ_ONE || mag64(hz) >= RFQ_ONE) {
            return flags | RF_FLAG_GYR_INVALID;
        }
        h2 = hx * hx + hy * hy + hz * hz; /* Q.60 */
        if (h2 >= ((int64_t)1 << 60)) {
            return flags | RF_FLAG_GYR_INVALID;
        }
        /* first-order rotor (1 - |h|^2 / 2, h) (eqs. 11-12), prediction p = q (x) r */
        qmul(q[0], q[1], q[2], q[3], (int32_t)(RFQ_ONE - rsh(h2, 31)), (int32_t)hx,
             (int32_t)hy, (int32_t)hz, q);
    }
    A[0] = (int32_t)rsh((int64_t)acc[0] * cf->am, cf->as);
    A[1] = (int32_t)rsh((int64_t)acc[1] * cf->am, cf->as);
    A[2] = (int32_t)rsh((int64_t)acc[2] * cf->am, cf->as);
    na = sq3(A);
    acc_ok = na > 0;
    if (acc_ok && st->gn2 == 0) {
        st->gn2 = na;
    }
    if (acc_ok) { /* the norm within a factor 8 of the reference (RF_PLAUSIBLE) */
        const int64_t g2 = st->gn2;
        acc_ok = (g2 >> 6) < na && (na >> 6) < g2;
        if (acc_ok) {
            st->arej_us = 0;
        } else {
            st->arej_us = add_sat(st->arej_us, w->dt_us);
            if (st->arej_us > RFQ_RESET_US) { /* REST_SEEN is 0 in the paper preset */
                st->gn2 = na;
                st->arej_us = 0;
            }
        }
    }
    if (out_of(acc, cf->acc_range)) {
        flags |= RF_FLAG_SATURATED;
        acc_ok = 0;
    }
    if (mag != NULL && cf->has_mag) {
        M[0] = (int32_t)rsh((int64_t)mag[0] * cf->mm, cf->ms);
        M[1] = (int32_t)rsh((int64_t)mag[1] * cf->mm, cf->ms);
        M[2] = (int32_t)rsh((int64_t)mag[2] * cf->mm, cf->ms);
        nm = sq3(M);
    }
    mag_ok = cf->has_mag && nm > 0;
    if (mag_ok && st->mn2 == 0 && acc_ok) {
        st->mn2 = nm;
    }
    if (mag_ok) {
        const int64_t m2 = st->mn2;
        mag_ok = (m2 >> 6) < nm && (nm >> 6) < m2;
        if (!mag_ok) {
            st->mrej_us = add_sat(st->mrej_us, w->dt_us);
            if (st->mrej_us > RFQ_RESET_US) {
                st->mn2 = nm;
                st->mrej_us = 0;
            }
        }
    }
    if (!acc_ok) {
        flags |= RF_FLAG_ACC_INVALID;
    }
    if (acc_ok) {
        if (mag_ok) {
            ok = triad(A, M, RFQ_QM, s);
        }
        if (!ok) {
            if (cf->has_mag) {
                flags |= RF_FLAG_MAG_INVALID;
            }
            if (init) { /* the predicted north in sensor coordinates keeps the heading */
                int32_t v[3];
                v[0] = (int32_t)(RFQ_ONE - rsh(mul(q[2], q[2]) + mul(q[3], q[3]), 29));
                v[1] = (int32_t)rsh(mul(q[1], q[2]) - mul(q[0], q[3]), 29);
                v[2] = (int32_t)rsh(mul(q[1], q[3]) + mul(q[0], q[2]), 29);
                ok = triad(A, v, 30, s);
            } else {
                ok = triad(A, north_x, 30, s);
            }
            if (!ok) {
                ok = triad(A, north_y, 30, s);
            }
            if (ok && !init) {
                qmul(cf->yw, 0, 0, cf->yz, s[0], s[1], s[2], s[3], s);
            }
        }
    }
    if (!init) {
        if (!ok) {
            return flags | RF_FLAG_UNINITIALIZED;
        }
        if (s[0] < 0) {
            s[0] = -s[0];
            s[1] = -s[1];
            s[2] = -s[2];
            s[3] = -s[3];
        }
        q[0] = s[0];
        q[1] = s[1];
        q[2] = s[2];
        q[3] = s[3];
        flags |= RF_FLAG_INITIALIZED;
        st->gn2 = na;
        if (mag_ok) {
            st->mn2 = nm;
        }
    } else if (ok) {
        const int32_t k = w->k, a = RFQ_ONE - w->k;
        if (cf->stateful && mul(s[0], q[0]) + mul(s[1], q[1]) + mul(s[2], q[2])
                                + mul(s[3], q[3]) < 0) { /* eqs. (3)-(4) */
            s[0] = -s[0];
            s[1] = -s[1];
            s[2] = -s[2];
            s[3] = -s[3];
        }
        /* eqs. (15)-(16): q = alpha p + (1 - alpha) s */
        q[0] = (int32_t)rsh(mul(a, q[0]) + mul(k, s[0]), 30);
        q[1] = (int32_t)rsh(mul(a, q[1]) + mul(k, s[1]), 30);
        q[2] = (int32_t)rsh(mul(a, q[2]) + mul(k, s[2]), 30);
        q[3] = (int32_t)rsh(mul(a, q[3]) + mul(k, s[3]), 30);
    }
    { /* renormalise: one Newton step near 1, else the fast inverse square root */
        const int64_t n2 = mul(q[0], q[0]) + mul(q[1], q[1]) + mul(q[2], q[2]) + mul(q[3], q[3]);
        const int64_t dev = n2 - ((int64_t)1 << 60);
        if (dev < ((int64_t)RFQ_NEWTON_BAND << 30) && dev > -((int64_t)RFQ_NEWTON_BAND << 30)) {
            const int32_t n = (int32_t)(3 * (RFQ_ONE / 2) - rsh(n2, 31));
            st->q[0] = mulq(q[0], n);
            st->q[1] = mulq(q[1], n);
            st->q[2] = mulq(q[2], n);
            st->q[3] = mulq(q[3], n);
        } else {
            int e;
            const int32_t m = isqrt_quake((uint64_t)n2, 60, &e);
            st->q[0] = apply(q[0], m, -e);
            st->q[1] = apply(q[1], m, -e);
            st->q[2] = apply(q[2], m, -e);
            st->q[3] = apply(q[3], m, -e);
        }
    }
    st->init = 1;
    return flags;
}

int rfq_step(rfq_state *st, const rfq_coef *cf, const int32_t gyr[3], const int32_t acc[3],
             const int32_t mag[3])
{
    return rfq_step_dt(st, cf, &cf->w, gyr, acc, mag);
}

void rfq_init(rfq_state *st)
{
    st->q[0] = RFQ_ONE;
    st->q[1] = st->q[2] = st->q[3] = 0;
    st->gn2 = st->mn2 = 0;
    st->arej_us = st->mrej_us = 0;
    st->init = 0;
    st->pad = 0;
}

int rfq_output(const rfq_state *st, const rfq_coef *cf, int flags, int32_t q[4])
{
    if ((flags & RF_FLAG_UNINITIALIZED) || !st->init) {
        q[0] = q[1] = q[2] = q[3] = 0;
        return 0;
    }
    qmul(cf->fw, cf->fx, cf->fy, cf->fz, st->q[0], st->q[1], st->q[2], st->q[3], q);
    return 1;
}

//------------------------------------------------------------------------------
// Weights of a time step (integers: a gap or a jittered sample at run time)

void rfq_weights(const rfq_coef *cf, uint32_t dt_us, rfq_weights_t *w)
{
    /* h's scale: gm 2^-gs per count and us, times dt_us, to 31 bits */
    const uint64_t p = (uint64_t)(uint32_t)cf->gm * dt_us;
    const int r = bitlen64(p) - 31;
    w->dt_us = dt_us;
    if (r > 0) {
        w->hm = (int32_t)((p + ((uint64_t)1 << (r - 1))) >> r);
        w->hs = cf->gs - r;
        if (w->hm < 0) { /* rounded up to 2^31 */
            w->hm = (int32_t)(p >> (r + 1));
            w->hs = cf->gs - r - 1;
        }
    } else {
        w->hm = (int32_t)p;
        w->hs = cf->gs;
    }
    if (cf->k_fixed >= 0) {
        w->k = cf->k_fixed;
    } else if (cf->itm == 0) { /* tau = inf: the gyro alone */
        w->k = 0;
    } else {
        /* k = 1 - exp(-x), x = dt / tau in Q1.30 */
        const int64_t x = (int64_t)(((uint64_t)dt_us * (uint32_t)cf->itm) >> cf->its);
        static const int32_t inv[6] = {0, RFQ_ONE, RFQ_ONE / 2, 357913941, RFQ_ONE / 4,
                                       214748365}; /* 1/n, Q1.30 */
        if (x >= 32 * (int64_t)RFQ_ONE) {
            w->k = RFQ_ONE;
        } else if (x <= RFQ_ONE / 16) {
            /* -expm1(-x) = x (1 - x/2 (1 - x/3 (1 - x/4 (1 - x/5)))), error < x^6/720 */
            int32_t t = RFQ_ONE;
            int j;
            for (j = 5; j >= 2; j--) {
                t = RFQ_ONE - mulq(mulq((int32_t)x, inv[j]), t);
            }
            w->k = mulq((int32_t)x, t);
        } else {
            /* exp(-x) = exp(-x / 2^n)^(2^n) */
            int n = 0, j;
            int64_t y = x;
            int32_t ey, t = RFQ_ONE;
            while (y > RFQ_ONE / 16) {
                y >>= 1;
                n++;
            }
            for (j = 5; j >= 1; j--) { /* exp(-y) = 1 - y (1 - y/2 (1 - ...)) */
                t = RFQ_ONE - mulq(mulq((int32_t)y, inv[j]), t);
            }
            ey = t;
            while (n-- > 0) {
                ey = mulq(ey, ey);
            }
            w->k = RFQ_ONE - ey;
        }
    }
}

//------------------------------------------------------------------------------
// Set-up (double, once)

/* v ~ m 2^-s with m in [2^30, 2^31), v > 0 (no libm) */
static void to_fixed(double v, int32_t *m, int32_t *s)
{
    int sh = 0;
    double r;
    while (v >= 2147483648.0) {
        v *= 0.5;
        sh--;
    }
    while (v < 1073741824.0) {
        v *= 2.0;
        sh++;
    }
    r = v + 0.5;
    if (r >= 2147483648.0) {
        r *= 0.5;
        sh--;
    }
    *m = (int32_t)r;
    *s = sh;
}

static int32_t q30(double v)
{
    const double r = v * 1073741824.0;
    return (int32_t)(r < 0.0 ? r - 0.5 : r + 0.5);
}

/* expm1(x), no libm (as rf_expm1 of csrc/rotorfusion.c) */
static double expm1_(double x)
{
    int n = 0;
    double e;
    while ((x > 0.0078125 || x < -0.0078125) && n < 1100) {
        x *= 0.5;
        n++;
    }
    e = x * (1.0 + x / 2.0 * (1.0 + x / 3.0 * (1.0 + x / 4.0 * (1.0 + x / 5.0 * (1.0 + x / 6.0 *
        (1.0 + x / 7.0 * (1.0 + x / 8.0)))))));
    while (n-- > 0) {
        e = e * (e + 2.0);
    }
    return e;
}

static int32_t count_range(double range, double lsb)
{
    const double c = range / lsb;
    int32_t r;
    if (!(c < 2147483647.0)) {
        return INT32_MAX;
    }
    r = (int32_t)c;
    return (double)r < c ? r + 1 : r; /* the least count with count * lsb >= range */
}

int rfq_coefficients(const rf_params *p, const rfq_scales *sc, double rate_hz, rf_frame frame,
                     int has_mag, rfq_coef *cf)
{
    /* NWU -> frame rotors and the yaw-zero rotors of rf_coefficients */
    static const double frames[3][6] = {
        {0.7071067811865475, 0.0, 0.0, 0.7071067811865475, 0.7071067811865476,
         -0.7071067811865476},                /* ENU */
        {0.0, 1.0, 0.0, 0.0, 1.0, 0.0},       /* NED */
        {1.0, 0.0, 0.0, 0.0, 1.0, 0.0},       /* NWU */
    };
    const double *fr = frames[(frame >= RF_FRAME_ENU && frame <= RF_FRAME_NWU) ? frame : 0];
    const double dt = 1.0 / rate_hz;
    double k;
    if (p->gyro_rotor != RF_ROTOR_FIRST || p->inv_sqrt != RF_ISQRT_QUAKE
        || !(p->tau_heading < 0.0) || p->rest_bias || !(p->bias_tau_motion > DBL_MAX)
        || p->acc_lp_tau != 0.0 || !(p->hard_iron_tau < 0.0)) {
        return -1; /* an extension of the defaults: not in this build */
    }
    if (!(rate_hz > 0.0) || !(sc->gyr_lsb > 0.0) || !(sc->acc_lsb > 0.0) || !(sc->mag_lsb > 0.0)
        || sc->acc_lsb * 32768.0 >= 1024.0 || sc->mag_lsb * 32768.0 >= 16384.0
        || !(p->alpha >= 0.0 ? p->alpha <= 1.0 : p->tau > 0.0)) {
        return -1;
    }
    to_fixed(sc->acc_lsb * (double)(1L << RFQ_QA), &cf->am, &cf->as);
    to_fixed(sc->mag_lsb * (double)(1L << RFQ_QM), &cf->mm, &cf->ms);
    to_fixed(sc->gyr_lsb * 0.5e-6 * 1073741824.0, &cf->gm, &cf->gs);
    if (cf->as < 1 || cf->ms < 1) {
        return -1;
    }
    if (p->alpha >= 0.0) {
        cf->k_fixed = q30(1.0 - p->alpha);
        cf->itm = cf->its = 0;
        k = 1.0 - p->alpha;
    } else {
        cf->k_fixed = -1;
        if (p->tau > DBL_MAX) {
            cf->itm = cf->its = 0;
            k = 0.0;
        } else {
            to_fixed(1e-6 / p->tau * 1073741824.0, &cf->itm, &cf->its);
            if (cf->its < 1) {
                return -1;
            }
            k = -expm1_(-dt / p->tau);
        }
    }
    /* the nominal step from the exact dt (rfq_weights would round it to whole us) */
    to_fixed(sc->gyr_lsb * dt * 0.5 * 1073741824.0, &cf->w.hm, &cf->w.hs);
    if (cf->w.hs < 1) {
        return -1;
    }
    cf->w.k = q30(k);
    cf->w.dt_us = (uint32_t)(dt * 1e6 + 0.5);
    cf->gap_us = p->gap_s * 1e6 >= 4294967295.0 ? UINT32_MAX : (uint32_t)(p->gap_s * 1e6 + 0.5);
    cf->gyr_range = count_range(p->gyr_range_dps * (3.14159265358979323846 / 180.0), sc->gyr_lsb);
    cf->acc_range = count_range(p->acc_range, sc->acc_lsb);
    cf->has_mag = has_mag ? 1 : 0;
    cf->stateful = p->stateful ? 1 : 0;
    cf->fw = q30(fr[0]);
    cf->fx = q30(fr[1]);
    cf->fy = q30(fr[2]);
    cf->fz = q30(fr[3]);
    cf->yw = q30(fr[4]);
    cf->yz = q30(fr[5]);
    return 0;
}

void rfq_to_double(const int32_t q30_[4], double out[4])
{
    int i;
    for (i = 0; i < 4; i++) {
        out[i] = (double)q30_[i] / 1073741824.0;
    }
}

//------------------------------------------------------------------------------
// End of file
