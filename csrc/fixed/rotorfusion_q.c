/* rotorfusion_q.c: the paper preset of rotorfusion in fixed point (see rotorfusion_q.h and
 * docs/fixed-point.md). Hand-written after rf_k_step of the generated csrc/rotorfusion.c,
 * branch for branch for the paper preset's switches. Q formats (value = integer * 2^-F,
 * "QI.F"; int16 counts in):
 *
 *   quaternions q, p, r, s, frame rotors  Q1.30 int32   |.| <= ~1.004 (the fast inverse
 *                                                        square root's 1.75e-3 included)
 *   gyro half-angle h = w dt / 2          Q1.30 int32   |h_i| < 1 (checked |h| < 1)
 *   acc A, mag M                          int32, fa / fm fraction bits chosen at set-up so
 *                                         that 32768 counts stay under 2^30 (+-16 g: Q9.22
 *                                         m/s^2; +-4900 uT: Q14.17 uT); their squared
 *                                         norms int64
 *   TRIAD inputs an, vn                   A, v shifted so that max |.| is in [2^29, 2^30)
 *   an x vn                               int64 (< 2^61), then shifted to [2^29, 2^30)
 *   unit a, c, n of the DCM               Q1.30 int32
 *   D and sums of the DCM rotor (eq. 9)   Q3.28 int32   D <= 4.02
 *   1/sqrt of a squared norm x            R = 2^59 / sqrt(x), x normalised to [2^58, 2^62)
 *   weights k, 1 - k                      Q1.30 int32   [0, 1]
 *   timers                                uint32 us     saturating
 *
 * Products are 32 x 32 -> 64 bits (SMULL/UMULL on a Cortex-M3, __aeabi_lmul on a
 * Cortex-M0+), shifted back with rounding (half up). */
#include "rotorfusion_q.h"

#include <float.h>

#define RFQ_MAGIC 0x5F3759DF          /* RF_QUAKE_MAGIC */
#define RFQ_RESET_US 2000000u         /* RF_REFERENCE_RESET_S, us */
#define RFQ_NEWTON_BAND (RFQ_ONE / 16) /* RF_RENORM_NEWTON 0.0625, Q1.30 */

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

/* 32 x 32 -> 64. The Cortex-M0/M0+ (ARMv6-M) has only a 32-bit MULS: there four 16 x 16
 * products, cheaper than libgcc's general 64 x 64 __aeabi_lmul (the same numbers: exact). */
#if defined(__ARM_ARCH_6M__) && !defined(RFQ_LIBGCC_MUL)
#if defined(__GNUC__)
__attribute__((noinline)) /* one copy: inlined, the step's code doubles */
#endif
static int64_t mul(int32_t a, int32_t b)
{
    const int32_t ah = a >> 16, bh = b >> 16;
    const uint32_t al = (uint32_t)a & 0xFFFFu, bl = (uint32_t)b & 0xFFFFu;
    const int32_t m1 = ah * (int32_t)bl, m2 = (int32_t)al * bh; /* |.| < 2^31 */
    uint32_t lo = al * bl, t;
    int32_t hi = ah * bh;
    t = (uint32_t)m1 << 16;
    lo += t;
    hi += (m1 >> 16) + (int32_t)(lo < t);
    t = (uint32_t)m2 << 16;
    lo += t;
    hi += (m2 >> 16) + (int32_t)(lo < t);
    return (int64_t)(((uint64_t)(uint32_t)hi << 32) | lo);
}

#if defined(__GNUC__)
__attribute__((noinline))
#endif
static uint64_t umul(uint32_t a, uint32_t b)
{
    const uint32_t ah = a >> 16, bh = b >> 16, al = a & 0xFFFFu, bl = b & 0xFFFFu;
    const uint32_t m1 = ah * bl, m2 = al * bh;
    uint32_t lo = al * bl, hi = ah * bh, t;
    t = m1 << 16;
    lo += t;
    hi += (m1 >> 16) + (lo < t);
    t = m2 << 16;
    lo += t;
    hi += (m2 >> 16) + (lo < t);
    return ((uint64_t)hi << 32) | lo;
}
#else
static RFQ_INLINE int64_t mul(int32_t a, int32_t b) { return (int64_t)a * (int64_t)b; }

static RFQ_INLINE uint64_t umul(uint32_t a, uint32_t b) { return (uint64_t)a * b; }
#endif

/* v / 2^s rounded (half up), s >= 1 */
static RFQ_INLINE int64_t rsh(int64_t v, int s) { return (v + ((int64_t)1 << (s - 1))) >> s; }

/* v * 2^s, rounded when s < 0 */
static RFQ_INLINE int64_t shl(int64_t v, int s)
{
    return s >= 0 ? (int64_t)((uint64_t)v << s) : rsh(v, -s);
}

/* Q1.30 product */
static RFQ_INLINE int32_t mulq(int32_t a, int32_t b) { return (int32_t)rsh(mul(a, b), 30); }

/* v * 2^s for int32 v, s of either sign (|result| < 2^31) */
static RFQ_INLINE int32_t shift32(int32_t v, int s)
{
    return s >= 0 ? (int32_t)((uint32_t)v << s) : v >> -s;
}

/* 1/sqrt(x) for an integer x in [2^58, 2^62), as rf_k_fast_inv_sqrt_quake computes it: the
 * seed from the bits of (float)x (rounded to nearest even, as the cast) and the magic, then one
 * Newton step y (1.5 - x y^2 / 2) (the float build's in double; here to ~2^-28). Returns
 * R = y 2^59, in (2^28, 2^30] (one Newton step never overshoots: y <= 1/sqrt(x)).
 *
 * Why an integer x serves: the callers' x is the square of a fixed-point vector, v^2 2^-2F;
 * scaling x by an even power of two 2^-2F scales the float bits' exponent by 2F, the seed's by
 * exactly F and the Newton step's result by exactly 2^F. So quake(v^2 2^-2F) = 2^F quake(v^2),
 * bit for bit, and the callers normalise v so that v^2 is in this range. */
static RFQ_INLINE int32_t rsqrt_quake(uint64_t x)
{
    const uint32_t hi = (uint32_t)(x >> 32), lo = (uint32_t)x;
    const int len = 32 + bitlen32(hi); /* 59 .. 62 bits */
    const int r = len - 56;             /* the float32 significand: hi >> r (24 bits) */
    uint32_t mant = hi >> r;
    const uint32_t below = hi & ((1u << r) - 1u), half = 1u << (r - 1);
    const uint32_t xn = (hi << (63 - len)) | (lo >> (len - 31)); /* x = xn 2^(len - 31) */
    int ex = len - 1;
    if (below > half || (below == half && (lo != 0u || (mant & 1u)))) {
        mant++;
        if (mant == (1u << 24)) {
            mant >>= 1;
            ex++;
        }
    }
    {
        const int32_t bits = (int32_t)(((uint32_t)(ex + 127) << 23) | (mant & 0x7FFFFFu));
        const int32_t i = RFQ_MAGIC - (bits >> 1);
        const int ey = (int)(i >> 23) - 127;                        /* -32 .. -29 */
        const uint32_t ym = ((uint32_t)i & 0x7FFFFFu) | 0x800000u; /* y0 = ym 2^(ey - 23) */
        const uint32_t u = (uint32_t)(umul(xn, ym) >> 24); /* x y0 = u 2^(len+ey-30) */
        const uint64_t t = umul(u, ym);                             /* x y0^2 = t 2^(len+2ey-53) */
        /* x y0^2 in Q1.30 (about 1: the shift 23 - len - 2 ey is 23 .. 26) */
        const uint32_t t30 = (uint32_t)(t >> (23 - len - 2 * ey));
        const uint32_t n31 = 3u * (uint32_t)RFQ_ONE - t30;        /* 1.5 - x y0^2 / 2, Q1.31 */
        /* y1 = ym n31 2^(ey - 54); R = y1 2^59 */
        return (int32_t)((uint32_t)(umul(ym, n31) >> 24) >> (-ey - 29));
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

static RFQ_INLINE uint32_t mag32(int32_t v) { return v < 0 ? -(uint32_t)v : (uint32_t)v; }

//------------------------------------------------------------------------------
// The measured rotor (csrc/rotorfusion.c rf_k_dcm_rotor, rf_k_triad_rotor)

/* Eqs. (6)-(10): the rotor of R = [n c a] (unit vectors, Q1.30), from the largest D. D and
 * the sums are taken in Q3.28 (int32: D <= 4.02 with the fast inverse square root's
 * errors). The four D sum to 4 exactly, so the largest is in [1, 4.02]: D 2^58 is in
 * rsqrt_quake's range (an even shift) and k = 1/(2 sqrt(D)) = R 2^-31. */
static RFQ_INLINE void dcm_rotor(const int32_t n[3], const int32_t c[3], const int32_t a[3],
                                 int32_t s[4])
{
    const int32_t one = RFQ_ONE >> 2;
    const int32_t n0 = n[0] >> 2, n1 = n[1] >> 2, n2 = n[2] >> 2;
    const int32_t c0 = c[0] >> 2, c1 = c[1] >> 2, c2 = c[2] >> 2;
    const int32_t a0 = a[0] >> 2, a1 = a[1] >> 2, a2 = a[2] >> 2;
    const int32_t d0 = one + n0 + c1 + a2, d1 = one + n0 - c1 - a2;
    const int32_t d2 = one - n0 + c1 - a2, d3 = one - n0 - c1 + a2;
    int32_t e[4], d, r;
    int i;
    if (d0 >= d1 && d0 >= d2 && d0 >= d3) {
        e[0] = d = d0;
        e[1] = a1 - c2;
        e[2] = n2 - a0;
        e[3] = c0 - n1;
    } else if (d1 >= d2 && d1 >= d3) {
        e[0] = a1 - c2;
        e[1] = d = d1;
        e[2] = c0 + n1;
        e[3] = a0 + n2;
    } else if (d2 >= d3) {
        e[0] = n2 - a0;
        e[1] = c0 + n1;
        e[2] = d = d2;
        e[3] = a1 + c2;
    } else {
        e[0] = c0 - n1;
        e[1] = a0 + n2;
        e[2] = a1 + c2;
        e[3] = d = d3;
    }
    r = rsqrt_quake((uint64_t)(uint32_t)d << 30);
    for (i = 0; i < 4; i++) {
        s[i] = (int32_t)(mul(e[i], r) >> 29); /* e 2^-28 R 2^-31, to Q1.30 */
    }
}

/* Eqs. (5)-(10): TRIAD with acc A primary and v secondary (any fixed-point scales: only their
 * directions and the mantissas of their norms matter, see rsqrt_quake), the sensor-to-NWU
 * rotor s (Q1.30). 0 (s untouched) when v is zero or parallel to A: |A x v|^2 <= 1e-12
 * |A|^2 |v|^2, as the float build (whose float32-range guard cannot fail here). A is not
 * zero; sa normalises it (norm_shift) and na = |A << sa|^2. */
static int triad(const int32_t A[3], int sa, int64_t na, const int32_t v[3], int32_t s[4])
{
    const uint32_t vtop = mag32(v[0]) | mag32(v[1]) | mag32(v[2]);
    int sv, sh, e;
    int32_t an[3], vn[3], cs[3], a[3], c[3], n[3];
    int64_t c0, c1, c2, nc;
    uint64_t top, lhs, rhs;
    int32_t r;
    if (vtop == 0u) {
        return 0;
    }
    sv = 30 - bitlen32(vtop);
    an[0] = shift32(A[0], sa);
    an[1] = shift32(A[1], sa);
    an[2] = shift32(A[2], sa);
    vn[0] = shift32(v[0], sv);
    vn[1] = shift32(v[1], sv);
    vn[2] = shift32(v[2], sv);
    c0 = mul(an[1], vn[2]) - mul(an[2], vn[1]); /* |.| < 2^61 */
    c1 = mul(an[2], vn[0]) - mul(an[0], vn[2]);
    c2 = mul(an[0], vn[1]) - mul(an[1], vn[0]);
    top = mag64(c0) | mag64(c1) | mag64(c2);
    if (top == 0u) {
        return 0; /* parallel */
    }
    sh = bitlen64(top) - 30; /* c to [2^29, 2^30) */
    if (sh > 0) {
        cs[0] = (int32_t)(c0 >> sh);
        cs[1] = (int32_t)(c1 >> sh);
        cs[2] = (int32_t)(c2 >> sh);
    } else {
        cs[0] = (int32_t)((uint32_t)c0 << -sh);
        cs[1] = (int32_t)((uint32_t)c1 << -sh);
        cs[2] = (int32_t)((uint32_t)c2 << -sh);
    }
    nc = sq3(cs);
    /* |c|^2 = nc 2^(2 sh) > 1e-12 |an|^2 |vn|^2 (1e12 = 1953125000 2^9), on the top bits */
    e = 2 * sh - 22; /* is lhs 2^e > rhs? */
    if (e < 4) {
        lhs = umul((uint32_t)((uint64_t)nc >> 31), 1953125000u);
        rhs = umul((uint32_t)((uint64_t)na >> 31), (uint32_t)((uint64_t)sq3(vn) >> 31));
        if (e <= -62 || !(e >= 0 ? lhs > (rhs >> e) : (lhs >> -e) > rhs)) {
            return 0;
        }
    }
    r = rsqrt_quake((uint64_t)na);
    a[0] = (int32_t)(mul(an[0], r) >> 29);
    a[1] = (int32_t)(mul(an[1], r) >> 29);
    a[2] = (int32_t)(mul(an[2], r) >> 29);
    r = rsqrt_quake((uint64_t)nc);
    c[0] = (int32_t)(mul(cs[0], r) >> 29);
    c[1] = (int32_t)(mul(cs[1], r) >> 29);
    c[2] = (int32_t)(mul(cs[2], r) >> 29);
    n[0] = (int32_t)((mul(c[1], a[2]) - mul(c[2], a[1])) >> 30);
    n[1] = (int32_t)((mul(c[2], a[0]) - mul(c[0], a[2])) >> 30);
    n[2] = (int32_t)((mul(c[0], a[1]) - mul(c[1], a[0])) >> 30);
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

/* counts -> the sensor's Q format (coefficients: (count * m + 2^15) >> 16) */
static RFQ_INLINE int32_t scale16(int32_t count, int32_t m)
{
    return (int32_t)rsh(mul(count, m), 16);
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
    int acc_ok, mag_ok, ok = 0, sa = 0;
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
    if (cf->ranges && out_of(gyr, cf->gyr_range)) {
        flags |= RF_FLAG_SATURATED;
    }
    if (init) {
        /* h = w dt / 2 (Q1.30); a rotation of 2 rad or more in one step is refused */
        int32_t hx, hy, hz;
        int64_t h2;
        if (w->hs == 16) { /* the usual step: |h_i| < 1 for any int16 count */
            hx = scale16(gyr[0], w->hm);
            hy = scale16(gyr[1], w->hm);
            hz = scale16(gyr[2], w->hm);
        } else { /* a long (or very short) step */
            const int64_t gx = w->hs ? rsh(mul(gyr[0], w->hm), w->hs) : mul(gyr[0], w->hm);
            const int64_t gy = w->hs ? rsh(mul(gyr[1], w->hm), w->hs) : mul(gyr[1], w->hm);
            const int64_t gz = w->hs ? rsh(mul(gyr[2], w->hm), w->hs) : mul(gyr[2], w->hm);
            if (mag64(gx) >= RFQ_ONE || mag64(gy) >= RFQ_ONE || mag64(gz) >= RFQ_ONE) {
                return flags | RF_FLAG_GYR_INVALID;
            }
            hx = (int32_t)gx;
            hy = (int32_t)gy;
            hz = (int32_t)gz;
        }
        h2 = mul(hx, hx) + mul(hy, hy) + mul(hz, hz); /* Q.60 */
        if (h2 >= ((int64_t)1 << 60)) {
            return flags | RF_FLAG_GYR_INVALID;
        }
        /* first-order rotor (1 - |h|^2 / 2, h) (eqs. 11-12), prediction p = q (x) r */
        qmul(q[0], q[1], q[2], q[3], (int32_t)(RFQ_ONE - rsh(h2, 31)), hx, hy, hz, q);
    }
    A[0] = scale16(acc[0], cf->am);
    A[1] = scale16(acc[1], cf->am);
    A[2] = scale16(acc[2], cf->am);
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
    if (cf->ranges && out_of(acc, cf->acc_range)) {
        flags |= RF_FLAG_SATURATED;
        acc_ok = 0;
    }
    if (mag != NULL && cf->has_mag) {
        M[0] = scale16(mag[0], cf->mm);
        M[1] = scale16(mag[1], cf->mm);
        M[2] = scale16(mag[2], cf->mm);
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
    } else {
        const int64_t nan = na << (2 * (sa = 30 - bitlen32(mag32(A[0]) | mag32(A[1])
                                                             | mag32(A[2]))));
        if (mag_ok) {
            ok = triad(A, sa, nan, M, s);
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
                ok = triad(A, sa, nan, v, s);
            } else {
                ok = triad(A, sa, nan, north_x, s);
            }
            if (!ok) {
                ok = triad(A, sa, nan, north_y, s);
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
        } else { /* (q / 2^b)^2 in [2^58, 2^62): quake(n2) = quake(that) 2^-b */
            const uint32_t top = mag32(q[0]) | mag32(q[1]) | mag32(q[2]) | mag32(q[3]);
            const int b = bitlen32(top) - 30, i2 = 2 * b;
            const int32_t r = rsqrt_quake(i2 >= 0 ? (uint64_t)n2 >> i2 : (uint64_t)n2 << -i2);
            /* 1/|q| = r 2^-59 2^-b (Q.60 units): q / |q| in Q1.30 = q r 2^(-29 - b) */
            st->q[0] = (int32_t)shl(mul(q[0], r), -29 - b);
            st->q[1] = (int32_t)shl(mul(q[1], r), -29 - b);
            st->q[2] = (int32_t)shl(mul(q[2], r), -29 - b);
            st->q[3] = (int32_t)shl(mul(q[3], r), -29 - b);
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
    /* h per count = gm 2^-gs dt_us: as hm 2^-16 (the step's fast path) when that keeps 24 or
     * more bits, else with hm normalised to 31 bits */
    const uint64_t p = (uint64_t)(uint32_t)cf->gm * dt_us;
    const int len = bitlen64(p);
    w->dt_us = dt_us;
    if (cf->gs >= 16 && len - (cf->gs - 16) >= 25 && len - (cf->gs - 16) <= 31) {
        const int r = cf->gs - 16;
        w->hm = (int32_t)(r ? (p + ((uint64_t)1 << (r - 1))) >> r : p);
        w->hs = 16;
        if (w->hm < 0) { /* rounded up to 2^31 */
            w->hm = INT32_MAX;
        }
    } else if (len > 31) {
        const int r = len - 31;
        w->hm = (int32_t)(p >> r);
        w->hs = cf->gs - r;
        if (w->hs < 0) { /* 2 rad or more per count: any non-zero count is refused */
            w->hm = INT32_MAX;
            w->hs = 0;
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

static double pow2(int n)
{
    double r = 1.0;
    for (; n > 0; n--) {
        r *= 2.0;
    }
    for (; n < 0; n++) {
        r *= 0.5;
    }
    return r;
}

/* fraction bits f for a sensor of this LSB: the largest with 32768 lsb 2^f < 2^30 */
static int32_t frac_bits(double lsb)
{
    int32_t f = 60;
    while (f > -60 && 32768.0 * lsb * pow2(f) >= 1073741824.0) {
        f--;
    }
    return f;
}

static int32_t q30(double v)
{
    const double r = v * 1073741824.0;
    return (int32_t)(r < 0.0 ? r - 0.5 : r + 0.5);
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
    const double *fr = frames[(unsigned)frame <= (unsigned)RF_FRAME_NWU ? (unsigned)frame : 0u];
    const double dt = 1.0 / rate_hz;
    double k;
    if (p->gyro_rotor != RF_ROTOR_FIRST || p->inv_sqrt != RF_ISQRT_QUAKE
        || !(p->tau_heading < 0.0) || p->rest_bias || !(p->bias_tau_motion > DBL_MAX)
        || p->acc_lp_tau != 0.0 || !(p->hard_iron_tau < 0.0)) {
        return -1; /* an extension of the defaults: not in this build */
    }
    if (!(rate_hz > 0.0) || !(sc->gyr_lsb > 0.0) || !(sc->acc_lsb > 0.0) || !(sc->mag_lsb > 0.0)
        || !(p->alpha >= 0.0 ? p->alpha <= 1.0 : p->tau > 0.0)) {
        return -1;
    }
    /* acc and mag: (count * m) >> 16 in the format whose fraction bits f keep 32768 counts
     * under 2^30 */
    cf->fa = frac_bits(sc->acc_lsb);
    cf->fm = frac_bits(sc->mag_lsb);
    cf->am = (int32_t)(sc->acc_lsb * pow2(16 + cf->fa) + 0.5);
    cf->mm = (int32_t)(sc->mag_lsb * pow2(16 + cf->fm) + 0.5);
    to_fixed(sc->gyr_lsb * 0.5e-6 * 1073741824.0, &cf->gm, &cf->gs);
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
            k = -rf_expm1(-dt / p->tau);
        }
    }
    /* the nominal step from the exact dt (rfq_weights would round it to whole us) */
    {
        const double h = sc->gyr_lsb * dt * 0.5 * 1073741824.0; /* h per count, Q1.30 */
        if (h * 65536.0 >= 16777216.0 && h * 65536.0 < 2147483647.0) {
            cf->w.hm = (int32_t)(h * 65536.0 + 0.5);
            cf->w.hs = 16;
        } else {
            to_fixed(h, &cf->w.hm, &cf->w.hs);
            if (cf->w.hs < 0) {
                return -1; /* 2 rad or more per count */
            }
        }
    }
    cf->w.k = q30(k);
    cf->w.dt_us = (uint32_t)(dt * 1e6 + 0.5);
    cf->gap_us = p->gap_s * 1e6 >= 4294967295.0 ? UINT32_MAX : (uint32_t)(p->gap_s * 1e6 + 0.5);
    cf->gyr_range = count_range(p->gyr_range_dps * (3.14159265358979323846 / 180.0), sc->gyr_lsb);
    cf->acc_range = count_range(p->acc_range, sc->acc_lsb);
    cf->ranges = cf->gyr_range != INT32_MAX || cf->acc_range != INT32_MAX;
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
