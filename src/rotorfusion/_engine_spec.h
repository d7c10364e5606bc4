/* Included by the builds for the presets' switches (_engine{64,32}_{default,paper,offline}.c)
 * between rotorfusion.h and rotorfusion.c.
 *
 * With the exact inverse square root these builds may fuse multiply-adds (numba's 'contract',
 * which the numba kernels use too) and, on x86-64 Linux with GCC, carry a second copy of their
 * loops for x86-64-v3 (AVX2, FMA) that the dynamic loader picks on such a CPU (target_clones):
 * they are compared with the generic build to 1e-12 (float32: 1e-5), not to the bit. The
 * generic build (-ffp-contract=off, setup.py) stays the one that equals the Python oracle to
 * the bit. With a fast inverse square root (a float32 bit trick on the argument) a fused
 * multiply-add's different rounding can move the argument across a float32 rounding boundary
 * (a 1e-7 step), so those builds keep the generic build's arithmetic. */
#if (RF_SPEC & RF_SPEC_ISQRT) == RF_ISQRT_EXACT
#if defined(__clang__)
#pragma STDC FP_CONTRACT ON
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=fast")
#if __GNUC__ >= 11 && defined(__x86_64__) && defined(__linux__)
#define RF_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#endif
#endif
#endif
#ifndef RF_CLONES
#define RF_CLONES
#endif
