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
 * 1e-12. Without it the paper preset ran 1.26x numba's time on this CPU. */
#if defined(__clang__)
#pragma STDC FP_CONTRACT ON
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=fast")
#endif
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ >= 11 && defined(__x86_64__) && \
    defined(__linux__)
#define RF_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#endif
#ifndef RF_CLONES
#define RF_CLONES
#endif
