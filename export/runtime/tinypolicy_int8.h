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

#define TP_INT8_VERSION 1

/* round(a * b / 2^31), half away from zero, saturating the one overflow (INT32_MIN^2). The
 * division toward zero is done with shifts, so no 64-bit divide is called on a Cortex-M0+. */
static inline int32_t tp_q_srdhm(int32_t a, int32_t b)
{
    int64_t ab;
    int64_t v;

    if (a == INT32_MIN && b == INT32_MIN) {
        return INT32_MAX;
    }
    ab = (int64_t)a * (int64_t)b;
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
    const int32_t left = shift > 0 ? shift : 0;
    const int32_t right = shift > 0 ? 0 : -shift;
    int64_t shifted = (int64_t)acc * (int64_t)((uint32_t)1u << (uint32_t)left);

    if (shifted > INT32_MAX) {
        shifted = INT32_MAX;
    } else if (shifted < INT32_MIN) {
        shifted = INT32_MIN;
    }
    return tp_q_rdbp(tp_q_srdhm((int32_t)shifted, m0), right);
}

static inline int8_t tp_q_clamp8(int32_t v)
{
    return (int8_t)(v > 127 ? 127 : (v < -128 ? -128 : v));
}

/* v (already divided by the input's scale, finite) rounded half away from zero, plus the zero
 * point, clamped to int8. Truncation and the remainder are exact in float for |v| <= 256. */
static inline int8_t tp_q_quantize(float v, int32_t zero_point)
{
    float t;
    float f;

    v = v > 256.0f ? 256.0f : (v < -256.0f ? -256.0f : v);
    t = (float)(int32_t)v;
    f = v - t;
    if (f >= 0.5f) {
        t += 1.0f;
    } else if (f <= -0.5f) {
        t -= 1.0f;
    }
    return tp_q_clamp8((int32_t)t + zero_point);
}

/* acc[c] = bias[c] + sum_k (x[k] - zero_point) * w[c * n_in + k], c < n_out. */
static inline void tp_q_fc(const int8_t *x, int32_t zero_point, const int8_t *w,
                           const int32_t *bias, uint32_t n_in, uint32_t n_out, int32_t *acc)
{
    uint32_t c;
    uint32_t k;

    for (c = 0u; c < n_out; ++c) {
        const int8_t *row = &w[c * n_in];
        int32_t a = bias[c];
        for (k = 0u; k < n_in; ++k) {
            a += ((int32_t)x[k] - zero_point) * (int32_t)row[k];
        }
        acc[c] = a;
    }
}

/* y[c] = lut[clamp8(requantize(acc[c]) + zero_point) + 128] (lut NULL: no activation). */
static inline void tp_q_requantize_lut(const int32_t *acc, const int32_t *m0, const int8_t *shift,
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
