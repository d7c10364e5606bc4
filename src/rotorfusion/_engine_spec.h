/* Included by the builds for the presets' switches (_engine{64,32}_{default,paper,offline}.c)
 * between rotorfusion.h and rotorfusion.c.
 *
 * On x86-64 Linux with GCC these builds carry three copies of their loops, one of which the
 * dynamic loader picks for the CPU (target_clones): x86-64-v4 (AVX-512: above all 32 vector
 * registers instead of 16, so that the step's ~100 live scalars spill less; numba's kernels,
 * compiled for the host CPU, have them too), x86-64-v3 (AVX2, FMA) and the baseline. The
 * package stays portable (one wheel for every x86-64 CPU); without target_clones (another
 * compiler or platform) the baseline copy alone is built.
 *
 * These builds also fuse multiply-adds (numba's 'contract', which the numba kernels use too;
 * only the v3 and v4 copies have the instruction): they are compared with the generic build to
 * 1e-12 (float32: 1e-5), not to the bit. The generic build (-ffp-contract=off, setup.py) stays
 * the one that equals the Python oracle to the bit. With a fast inverse square root (a float32
 * bit trick on the argument, the paper preset) a fused multiply-add's different rounding can,
 * rarely (a double's last bit crossing a float32 rounding boundary, ~1e-9 per cast), move the
 * argument by a float32 step and the result by ~1e-7, as in the numba kernels (the C-vs-numba
 * tests allow 1e-5 there); on the tests' data the paper build still equals the generic one to
 * 1e-12. Without it the paper preset ran 1.26x numba's time on this CPU.
 *
 * And they assume no floating-point trap (GCC's -fno-trapping-math; LLVM's default, which
 * numba's kernels get): nothing here traps on or reads the exception flags, so GCC may hoist
 * and if-convert floating-point operations. No result changes by it (the generic build keeps
 * GCC's default). Measured on the float64 step: paper preset 48.4 -> 43.7 ns/sample,
 * FilterParams() 200 -> 195 (float32: within 1 %). */
#if defined(__clang__)
#pragma STDC FP_CONTRACT ON
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=fast", "no-trapping-math")
#endif
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11 && defined(__x86_64__) && \
    defined(__linux__)
#define RF_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
#ifndef RF_CLONES
#define RF_CLONES
#endif

/* The float32 builds: 1 / sqrt(y) and x / sqrt(y) (RF_RSQRT, RF_DIV_SQRT of rotorfusion.c) by
 * the CPU's reciprocal square root estimate (rsqrtss, 12 bits) and one Newton step (to ~1e-7
 * relative, a few float32 units in the last place), instead of a square root and a division:
 * what numba's float32 kernels compile those to ('afn', _jit.FASTMATH), all in float32. Only
 * for a y whose float32 is normal (FLT_MIN <= y <= FLT_MAX): zero, subnormal, infinite,
 * negative and NaN arguments take the IEEE quotient, so that 1/sqrt(0) stays inf and a NaN
 * stays NaN. The estimate's bits are the CPU's (Intel and AMD differ in them): these builds
 * may differ between CPUs in the last bits, as numba's do; the generic float32 build (and
 * every float64 build) takes the correctly rounded quotient. About 5 % of the float32 step. */
#if !defined(RF_DOUBLE) && defined(__SSE__) && (defined(__GNUC__) || defined(__clang__))
#include <immintrin.h>
#include <math.h>
#include <stdint.h>
#include <string.h>
/* x / sqrt(y); x 1 for 1 / sqrt(y) (the product with 1 is folded away) */
static inline __attribute__((always_inline)) float rf_engine_div_sqrt(float x, float y)
{
    uint32_t b;
    memcpy(&b, &y, sizeof b);
    if (b - 0x00800000u < 0x7f000000u) { /* 0x00800000 (FLT_MIN) <= b <= 0x7f7fffff (FLT_MAX) */
        const float r = _mm_cvtss_f32(_mm_rsqrt_ss(_mm_set_ss(y)));
        return x * (r * (1.5f - 0.5f * ((y * r) * r)));
    }
    return x / sqrtf(y);
}
#define RF_RSQRT(y) rf_engine_div_sqrt(1.0f, (y))
#define RF_DIV_SQRT(x, y) rf_engine_div_sqrt((x), (y))
#endif
