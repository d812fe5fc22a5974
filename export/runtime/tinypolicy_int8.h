/*
 * tinypolicy_int8.h - the integer kernels of an int8 export (model-independent, shared by every
 * int8 export beside tinypolicy_runtime.h).
 *
 * TensorFlow Lite's int8 arithmetic, written so that export/quantize.py (numpy int64) computes
 * the same bits: int32 accumulators of (x - zero point) * w, requantisation by a Q31 multiplier
 * and a shift (SaturatingRoundingDoublingHighMul, RoundingDivideByPOT), lookup tables for the
 * activations. C99, no allocation, no libm, every loop bounded by its arguments. Right shifts of
 * negative values are arithmetic on every compiler this project builds with (gcc, clang,
 * arm-none-eabi-gcc document it), as TFLite relies on too.
 */
#ifndef TINYPOLICY_INT8_H
#define TINYPOLICY_INT8_H

#include <stdint.h>
#include <string.h> /* memcpy: a float's bits without type punning */

#define TP_INT8_VERSION 1

/* The per-layer kernels are called once per layer. On ARMv6-M (Cortex-M0/M0+: small flash,
 * no DSP path to specialise) they are kept out of line, one copy of each for a call per layer;
 * elsewhere the compiler inlines them with each layer's sizes (fewer cycles). */
#if defined(__GNUC__) && defined(__ARM_ARCH_6M__)
#define TP_Q_KERNEL static __attribute__((noinline, unused))
#else
#define TP_Q_KERNEL static inline
#endif

/* a * b exactly. ARMv6-M (Cortex-M0/M0+) has no 32 x 32 -> 64 multiply and libgcc's 64 x 64
 * one costs ~80 instructions there: four 16 x 16 products instead (~20). */
static inline int64_t tp_q_mul64(int32_t a, int32_t b)
{
#if defined(__ARM_ARCH_6M__)
    const int32_t ah = a >> 16;
    const int32_t bh = b >> 16;
    const uint32_t al = (uint32_t)a & 0xFFFFu;
    const uint32_t bl = (uint32_t)b & 0xFFFFu;
    /* a = ah 2^16 + al, b = bh 2^16 + bl with ah, bh signed and al, bl unsigned 16-bit */
    const int64_t cross = (int64_t)(ah * (int32_t)bl) + (int64_t)((int32_t)al * bh);
    /* the sum in uint64 (modulo 2^64, no signed overflow), read back as the int64 it is */
    const uint64_t sum = ((uint64_t)(int64_t)(ah * bh) << 32) + ((uint64_t)cross << 16)
        + (uint64_t)(al * bl);
    return (int64_t)sum;
#else
    return (int64_t)a * (int64_t)b;
#endif
}

/* round(a * b / 2^31), half away from zero, saturating the one overflow (INT32_MIN^2). The
 * division toward zero is done with shifts, so no 64-bit divide is called on a Cortex-M0+. */
static inline int32_t tp_q_srdhm(int32_t a, int32_t b)
{
    int64_t ab;
    int64_t v;

    if (a == INT32_MIN && b == INT32_MIN) {
        return INT32_MAX;
    }
    ab = tp_q_mul64(a, b);
    v = ab + (ab >= 0 ? ((int64_t)1 << 30) : (1 - ((int64_t)1 << 30)));
    return (int32_t)(v >= 0 ? (v >> 31) : -((-v) >> 31));
}

/* x / 2^exponent rounded half away from zero, exponent in [0, 31]. */
static inline int32_t tp_q_rdbp(int32_t x, int32_t exponent)
{
    const int32_t mask = (int32_t)((1u << (uint32_t)exponent) - 1u);
    const int32_t remainder = x & mask;
    const int32_t threshold = (mask >> 1) + (x < 0 ? 1 : 0);
    return (x >> exponent) + (remainder > threshold ? 1 : 0);
}

/* acc * m0 * 2^(shift - 31), rounded (TFLite's MultiplyByQuantizedMultiplier); the left shift
 * saturates to int32. */
static inline int32_t tp_q_requantize(int32_t acc, int32_t m0, int32_t shift)
{
    int32_t x = acc;

    if (shift > 0) { /* a multiplier >= 1 (rare: a layer that widens its range) */
        if (acc > (INT32_MAX >> shift)) {
            x = INT32_MAX;
        } else if (acc < (INT32_MIN >> shift)) {
            x = INT32_MIN;
        } else {
            x = (int32_t)((uint32_t)acc << (uint32_t)shift);
        }
    }
    return tp_q_rdbp(tp_q_srdhm(x, m0), shift > 0 ? 0 : -shift);
}

static inline int8_t tp_q_clamp8(int32_t v)
{
    return (int8_t)(v > 127 ? 127 : (v < -128 ? -128 : v));
}

/* One float input to int8 with integer operations only (export/quantize.py, InputMap):
 * clamp8(round_half_up(x * A + C)) with A = a * 2^(exp - 16) given as its 16-bit mantissa a
 * and the shift that yields TP_Q_INPUT_F fractional bits for x's biased exponent 0, and C in
 * that fixed point. x must be finite (the caller checks); subnormals read as 0. */
#define TP_Q_INPUT_MANTISSA_BITS 16
#define TP_Q_INPUT_F 12
#define TP_Q_INPUT_SATURATION 16777216 /* 2^24 */
static inline int8_t tp_q_input(float x, uint32_t a, int32_t shift, int32_t c)
{
    uint32_t bits;
    int32_t exponent;
    int32_t r;
    int32_t t;
    uint32_t p;

    memcpy(&bits, &x, sizeof bits);
    exponent = (int32_t)((bits >> 23) & 0xFFu);
    p = (((bits & 0x7FFFFFu) | 0x800000u) >> (24 - TP_Q_INPUT_MANTISSA_BITS)) * a;
    r = shift - exponent;
    if (exponent == 0) {
        t = 0;
    } else if (r <= 0) { /* p >= 2^30: beyond the saturation */
        t = TP_Q_INPUT_SATURATION;
    } else if (r >= 32) {
        t = 0;
    } else {
        p >>= (uint32_t)r;
        t = p > (uint32_t)TP_Q_INPUT_SATURATION ? TP_Q_INPUT_SATURATION : (int32_t)p;
    }
    if ((bits >> 31) != 0u) {
        t = -t;
    }
    return tp_q_clamp8((t + c + (1 << (TP_Q_INPUT_F - 1))) >> TP_Q_INPUT_F);
}

#if defined(__ARM_FEATURE_DSP) && __ARM_FEATURE_DSP
#include <arm_acle.h>
#define TP_Q_DUAL_MAC 1 /* SMLAD: two 16-bit products per instruction (Cortex-M4, M7, M33) */
/* bytes 1 and 3 sign-extended to int16 pairs in one instruction (ACLE has no __sxtb16 with
 * its rotation before GCC 13) */
static inline int16x2_t tp_q_sxtb16_ror8(int8x4_t v)
{
    int16x2_t r;
    __asm__("sxtb16 %0, %1, ror #8" : "=r"(r) : "r"(v));
    return r;
}

/* two int8 values as the int16 pair (lo, hi) of one word */
static inline int16x2_t tp_q_pair(int8_t lo, int8_t hi)
{
    return (int16x2_t)((uint32_t)(uint16_t)(int16_t)lo | ((uint32_t)(uint16_t)(int16_t)hi << 16));
}
#else
#define TP_Q_DUAL_MAC 0
#endif

/* Words of scratch tp_q_fc needs for n_in inputs (two per group of four). */
#define TP_Q_FC_SCRATCH(n_in) (2u * ((n_in) / 4u) + 1u)

/* acc[c] = bias[c] + sum_k x[k] * w[c * n_in + k], c < n_out. The input's zero point is
 * folded into the bias by the generator (bias - zp * sum_k w), as TFLite does: the same
 * integers as sum_k (x[k] - zp) * w. Integer sums do not depend on their order, so the dual-MAC
 * path (each group of four inputs packed once as int16 pairs (x0, x2), (x1, x3); each row's
 * four weights sign-extended by SXTB16 as (w0, w2) and, rotated, (w1, w3)) gives the same bits
 * as the plain one. ``scratch`` holds TP_Q_FC_SCRATCH(n_in) words (unused without the DSP
 * extension). */
TP_Q_KERNEL void tp_q_fc(const int8_t *x, const int8_t *w, const int32_t *bias, uint32_t n_in,
                           uint32_t n_out, int32_t *acc, int32_t *scratch)
{
    const uint32_t groups = n_in / 4u;
    uint32_t c;
    uint32_t k;
    uint32_t g;

#if TP_Q_DUAL_MAC
    for (g = 0u; g < groups; ++g) {
        const int8_t *q = &x[4u * g];
        scratch[2u * g] = tp_q_pair(q[0], q[2]);
        scratch[2u * g + 1u] = tp_q_pair(q[1], q[3]);
    }
#else
    (void)scratch;
#endif
    c = 0u;
#if TP_Q_DUAL_MAC
    for (; c + 2u <= n_out; c += 2u) { /* two rows per pass: each input word loaded once */
        const int8_t *r0 = &w[c * n_in];
        const int8_t *r1 = &w[(c + 1u) * n_in];
        int32_t a0 = bias[c];
        int32_t a1 = bias[c + 1u];
        for (g = 0u; g < groups; ++g) {
            const int16x2_t x02 = scratch[2u * g];
            const int16x2_t x13 = scratch[2u * g + 1u];
            int8x4_t w0;
            int8x4_t w1;
            memcpy(&w0, &r0[4u * g], sizeof w0);
            memcpy(&w1, &r1[4u * g], sizeof w1);
            a0 = __smlad(__sxtb16(w0), x02, a0);
            a0 = __smlad(tp_q_sxtb16_ror8(w0), x13, a0);
            a1 = __smlad(__sxtb16(w1), x02, a1);
            a1 = __smlad(tp_q_sxtb16_ror8(w1), x13, a1);
        }
        for (k = 4u * groups; k < n_in; ++k) {
            a0 += (int32_t)x[k] * r0[k];
            a1 += (int32_t)x[k] * r1[k];
        }
        acc[c] = a0;
        acc[c + 1u] = a1;
    }
#endif
    for (; c < n_out; ++c) {
        const int8_t *row = &w[c * n_in];
        int32_t a = bias[c];
#if TP_Q_DUAL_MAC
        for (g = 0u; g < groups; ++g) {
            int8x4_t w4;
            memcpy(&w4, &row[4u * g], sizeof w4);
            a = __smlad(__sxtb16(w4), scratch[2u * g], a);
            a = __smlad(tp_q_sxtb16_ror8(w4), scratch[2u * g + 1u], a);
        }
        k = 4u * groups;
#else
        for (g = 0u, k = 0u; g < groups; ++g, k += 4u) {
            a += (int32_t)x[k] * row[k] + (int32_t)x[k + 1u] * row[k + 1u]
                + (int32_t)x[k + 2u] * row[k + 2u] + (int32_t)x[k + 3u] * row[k + 3u];
        }
#endif
        for (; k < n_in; ++k) {
            a += (int32_t)x[k] * row[k];
        }
        acc[c] = a;
    }
}

/* y[c] = lut[clamp8(requantize(acc[c]) + zero_point) + 128] (lut NULL: no activation). */
TP_Q_KERNEL void tp_q_requantize_lut(const int32_t *acc, const int32_t *m0, const int8_t *shift,
                                       int32_t zero_point, const int8_t *lut, uint32_t n,
                                       int8_t *y)
{
    uint32_t c;

    for (c = 0u; c < n; ++c) {
        const int8_t q = tp_q_clamp8(tp_q_requantize(acc[c], m0[c], shift[c]) + zero_point);
        y[c] = lut != 0 ? lut[(int32_t)q + 128] : q;
    }
}

#endif /* TINYPOLICY_INT8_H */
