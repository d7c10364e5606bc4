/**
 * @file rotorfusion_q.h
 * @brief The paper preset of rotorfusion (FilterParams.paper(): Kusaka & Tanaka 2022) in
 * fixed point: int32/int64 arithmetic only, for cores without an FPU (Cortex-M0+/M3).
 *
 * Hand-written (not generated), C99. It follows rf_k_step of csrc/rotorfusion.c for the
 * paper preset's switches (first-order gyro rotor, stateful rotor, one blend with weight
 * k = 1 - exp(-dt/tau) or 1 - alpha, TRIAD/DCM measured rotor, the fast inverse square root
 * "quake" emulated in integers, renormalisation every step) and for that preset's bad-sample
 * handling (zero acc, zero or unusable mag, acc parallel to mag, acc/mag norms against their
 * references, gaps and saturation when gap_s / gyr_range_dps / acc_range are finite).
 * No other configuration: rfq_coefficients refuses parameters with any extension on
 * (the defaults' split corrections, rest bias, bias integral, acc low-pass, hard-iron fit,
 * the third-order or exact gyro rotor, the exact inverse square root).
 *
 * No float or double in rfq_step/rfq_step_dt/rfq_weights/rfq_output; no libm, no malloc, no
 * globals. rfq_coefficients computes in double once at set-up (as rf_coefficients does);
 * rfq_to_double is for tests. Signed right shifts are assumed arithmetic (GCC, Clang, IAR,
 * Keil all do so). docs/fixed-point.md has the Q formats and the ranges.
 *
 * Inputs: raw sensor counts (int16 readings widened to int32), sensor frame, with the size of
 * one count given once in rfq_scales. Output: the sensor-to-earth quaternion (w, x, y, z) in
 * Q1.30 (1.0 = 2^30).
 */
#ifndef ROTORFUSION_Q_H
#define ROTORFUSION_Q_H

//------------------------------------------------------------------------------
// Includes

#include <stdint.h>
#include "rotorfusion.h" /* rf_params, rf_frame, RF_FLAG_* (no code of rotorfusion.c is needed
                            but rf_params_paper, to fill the parameters, and rf_expm1, at
                            set-up) */

#ifdef __cplusplus
extern "C" {
#endif

//------------------------------------------------------------------------------
// Definitions

#define RFQ_ONE ((int32_t)1 << 30) /* 1.0 in Q1.30 */

/** @brief The size of one count of each sensor (set-up only). For an int16 sensor with full
 * scale FS: FS / 32768 (e.g. gyro 2000 deg/s: 2000 / 32768 * pi / 180 rad/s). The counts
 * must be those of an int16 sensor: -32768 .. 32767 (the Q formats are chosen for them). */
typedef struct {
    double gyr_lsb; /* rad/s per count */
    double acc_lsb; /* m/s^2 per count */
    double mag_lsb; /* uT per count */
} rfq_scales;

/** @brief The per-sample weights of one time step (rfq_weights; the nominal step's are in
 * rfq_coef). */
typedef struct {
    int32_t hm;     /* gyro count -> h = w dt / 2 in Q1.30: h = (count * hm) >> hs
                       (hs = 16 for the usual steps: the step's fast path) */
    int32_t hs;
    int32_t k;      /* weight of the measured rotor, Q1.30 (0 .. 2^30) */
    uint32_t dt_us; /* the step, us (the reference-reset timers, the gap test) */
} rfq_weights_t;

/** @brief Coefficients (caller-owned, computed once by rfq_coefficients; private by contract). */
typedef struct {
    rfq_weights_t w;   /* the nominal step's weights (rate given to rfq_coefficients) */
    int32_t am, fa;    /* acc count -> m/s^2 with fa fraction bits: (count * am) >> 16 */
    int32_t mm, fm;    /* mag count -> uT with fm fraction bits: (count * mm) >> 16 */
    int32_t gm, gs;    /* rfq_weights: h per count and us, Q1.30: gm * 2^-gs */
    int32_t itm, its;  /* rfq_weights: dt/tau in Q1.30 = (dt_us * itm) >> its */
    int32_t k_fixed;   /* -1: k from tau; else the constant 1 - alpha, Q1.30 */
    uint32_t gap_us;   /* dt above this: a gap (UINT32_MAX: never, the paper preset) */
    int32_t gyr_range; /* |count| >= this: saturated (INT32_MAX: never) */
    int32_t acc_range; /* |count| >= this: saturated, acc unused (INT32_MAX: never) */
    int32_t ranges;    /* 0: neither range is checked (the paper preset) */
    int32_t has_mag;   /* 1: 9-axis, 0: 6-axis */
    int32_t stateful;  /* 1: the stateful rotor (eqs. 3-4), 0: the plain DCM rotor */
    int32_t fw, fx, fy, fz; /* NWU -> output frame rotor, Q1.30 */
    int32_t yw, yz;    /* yaw-zero rotor of a 6-axis start, Q1.30 */
} rfq_coef;

/** @brief The filter state (caller-owned; private by contract). 48 bytes (rfq_coef: 100). */
typedef struct {
    int32_t q[4];      /* orientation sensor -> NWU, Q1.30, unit norm */
    int64_t gn2;       /* acc reference norm^2, (m/s^2)^2 with 2 fa fraction bits; 0: not set */
    int64_t mn2;       /* mag reference norm^2, uT^2 with 2 fm fraction bits; 0: not set */
    uint32_t arej_us;  /* time the acc norm has been implausible, us (< 2 s + dt) */
    uint32_t mrej_us;  /* time the mag norm has been implausible, us (< 2 s + dt) */
    int32_t init;      /* 0: not initialised */
    int32_t pad;
} rfq_state;

//------------------------------------------------------------------------------
// Function declarations

/** @brief The coefficients of @p params (must be the paper preset's switches: see above) for
 * the sampling rate @p rate_hz, sensors of @p scales, output @p frame, with or without
 * (@p has_mag 0) magnetometer. Double arithmetic, once. @return 0, or -1 if @p params uses
 * what this build does not have (or a scale is outside the ranges above). */
int rfq_coefficients(const rf_params *params, const rfq_scales *scales, double rate_hz,
                     rf_frame frame, int has_mag, rfq_coef *coef);

/** @brief The weights of a time step of @p dt_us microseconds (a gap, a jittered sample),
 * integers only: k = 1 - exp(-dt/tau) to ~1e-8, h's scale exact to 2^-30. */
void rfq_weights(const rfq_coef *coef, uint32_t dt_us, rfq_weights_t *w);

/** @brief Reset @p state: not initialised (the first usable sample initialises it). */
void rfq_init(rfq_state *state);

/** @brief One sample at the nominal rate: raw counts, sensor frame; @p mag may be NULL
 * (6-axis). @return the sample's RF_FLAG_* bits, as rf_step's for the same sample. */
int rfq_step(rfq_state *state, const rfq_coef *coef, const int32_t gyr[3], const int32_t acc[3],
             const int32_t mag[3]);

/** @brief One sample of a step given by @p w (rfq_weights). */
int rfq_step_dt(rfq_state *state, const rfq_coef *coef, const rfq_weights_t *w,
                const int32_t gyr[3], const int32_t acc[3], const int32_t mag[3]);

/** @brief The orientation sensor -> @p frame (of the coefficients), Q1.30 (w, x, y, z).
 * @return 1, or 0 (and q = 0) while not initialised (@p flags has RF_FLAG_UNINITIALIZED). */
int rfq_output(const rfq_state *state, const rfq_coef *coef, int flags, int32_t q[4]);

/** @brief Q1.30 -> double (tests, host tools). */
void rfq_to_double(const int32_t q30[4], double out[4]);

#ifdef __cplusplus
}
#endif

#endif

//------------------------------------------------------------------------------
// End of file
