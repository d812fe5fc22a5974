/**
 * @file tinypolicy_runtime.h
 * @brief The model-independent runtime of every tinypolicy export: fast float math, the ELU
 *        kernel, the angle wrap, the finiteness test and the VLDM switches.
 *
 * Copied verbatim into every export directory (the source is export/runtime/ in tinypolicy):
 * two exports of different networks share this file byte for byte and differ only in their
 * model files (policy.h, policy.c, policy_vectors.h). A model file checks
 * TP_RUNTIME_VERSION, so a stale copy fails at compile time instead of computing something
 * else. Bump the version on every change of this file.
 *
 * Everything is static inline (or a macro): include it in any number of translation units.
 * The approximations and their tested error bounds are described in export/fastmath.py and
 * checked by tests/export/test_export_fastmath.py. IEEE 754 semantics are required: never
 * build with -ffast-math.
 *
 * C99 and C++17 (hex-float literals); no libm, no heap, no recursion, bounded loops.
 */
#ifndef TINYPOLICY_RUNTIME_H
#define TINYPOLICY_RUNTIME_H

#include <stdint.h>

/** @brief Version of this runtime; every model file requires exactly this one. */
#define TP_RUNTIME_VERSION 2

/** @brief Bit access to a float; union punning is defined behaviour in C99 (6.5.2.3, fn. 82). */
typedef union {
    float f;    /**< the value */
    uint32_t u; /**< its IEEE 754 binary32 bits */
} tp_bits_t;

/*
 * a * b + c, fused where the FPU has it (one instruction, one rounding). GCC needs the builtin
 * (ISO C modes turn contraction off); clang contracts under the pragma (its builtin would call
 * libm's fmaf on bare metal). Without an FMA unit it is a plain multiply-add. Define
 * TP_FUSED_MADD to fuse on any compiler and target (libm's fmaf where there is no FMA unit): a
 * host build that computes bit for bit what an FMA target computes (the SIL's pil tier).
 */
#if defined(TP_FUSED_MADD)
/** @brief a * b + c with one rounding, on every target. */
#define TP_MADD(a, b, c) __builtin_fmaf((a), (b), (c))
#elif defined(__clang__)
#pragma STDC FP_CONTRACT ON
/** @brief a * b + c, contracted to one FMA where the target has one. */
#define TP_MADD(a, b, c) ((a) * (b) + (c))
#elif defined(__GNUC__) && defined(__ARM_FEATURE_FMA)
#define TP_MADD(a, b, c) __builtin_fmaf((a), (b), (c))
#else
#define TP_MADD(a, b, c) ((a) * (b) + (c))
#endif

/*
 * GCC and clang never merge float loads into one VLDM, and never build 2^k in the FPU: on an
 * ARM FPU the weight rows are loaded by one VLDM each (the model file) and ELU's exp is inline
 * asm (below). Values and arithmetic are the same either way, so both give bit-identical
 * results. Define TP_NO_VLDM to build the plain C everywhere.
 */
#if defined(__GNUC__) && defined(__ARM_FP) && ((__ARM_FP & 4) != 0) && !defined(TP_NO_VLDM)
/** @brief 1 where weight rows are loaded by inline-asm VLDM (ARM single-precision FPU). */
#define TP_VLDM 1
#else
#define TP_VLDM 0
#endif
#if TP_VLDM && defined(__ARM_FEATURE_FMA)
/** @brief 1 where ELU's negative branch is inline asm (ARM FPU with VFMA). */
#define TP_ASM_FMA 1
#else
#define TP_ASM_FMA 0
#endif

#define TP_PI 0x1.921fb6p+1f         /**< pi rounded to float */
#define TP_TWO_PI 0x1.921fb6p+2f     /**< 2 pi rounded to float */
#define TP_TWO_PI_BITS 0x40c90fdbu   /**< the bits of TP_TWO_PI */
#define TP_TWO_PI_MANT 0x00c90fdbu   /**< its mantissa with the implicit bit */
#define TP_TWO_PI_EXP 0x81           /**< its biased exponent */
#define TP_ROUND_MAGIC 0x1.8p+23f    /**< (v + this) - this rounds |v| < 2^22 to an integer */
#define TP_EXP_CUTOFF (-0x1.18p+4f)  /**< -17.5: exp(x) < 2.6e-8, half an ulp of 1, below it */
#define TP_EXP_CUTOFF_BITS 0xc18c0000u /**< the bits of TP_EXP_CUTOFF */
#define TP_TANH_SATURATION 0x1.233334p+3f /**< 9.1: tanh(x) rounds to 1 above it */

#define TP_SIGN_BIT 0x80000000u     /**< the sign bit of a float */
#define TP_MANT_MASK 0x007fffffu    /**< its mantissa field */
#define TP_IMPLICIT_BIT 0x00800000u /**< the implicit leading bit of a normal mantissa */

/**
 * @brief Exact fmod(x, TP_TWO_PI) for finite |x| > TP_TWO_PI.
 *
 * Bit-serial long division, as musl's fmodf: at most 126 + 23 iterations, no libm.
 * @param x finite value, |x| > TP_TWO_PI
 * @return the remainder, with the sign of x
 */
static inline float tp_fmod_two_pi(float x)
{
    tp_bits_t v;
    uint32_t sign;
    uint32_t m;
    int32_t ex;

    v.f = x;
    sign = v.u & TP_SIGN_BIT;
    ex = (int32_t)((v.u >> 23) & 0xffu);
    m = (v.u & TP_MANT_MASK) | TP_IMPLICIT_BIT;
    for (; ex > TP_TWO_PI_EXP; --ex) {
        if (m >= TP_TWO_PI_MANT) {
            m -= TP_TWO_PI_MANT;
        }
        m <<= 1;
    }
    if (m >= TP_TWO_PI_MANT) {
        m -= TP_TWO_PI_MANT;
    }
    if (m == 0u) {
        v.u = sign;
        return v.f;
    }
    while (m < TP_IMPLICIT_BIT) { /* the result is normal: ex stays >= 0x81 - 23 */
        m <<= 1;
        --ex;
    }
    v.u = sign | ((uint32_t)ex << 23) | (m & TP_MANT_MASK);
    return v.f;
}

/**
 * @brief Angle wrapped to [-pi, pi), bit for bit the torch reference (export/deployable.py).
 *
 * r = fmod(a + pi, 2 pi), plus 2 pi if r < 0, minus pi, all in float; fmod is exact. The
 * common cases (|a| < 3 pi) cost at most two comparisons and two additions.
 * @param a angle in rad, any value (NaN stays NaN)
 * @return the wrapped angle
 */
static inline float tp_wrap_angle(float a)
{
    tp_bits_t t;
    float r;

    t.f = a + TP_PI;
    /* 0 <= t < 2 pi in one unsigned compare: for t >= +0 the bits grow with the value, a
     * negative t (sign bit) or a NaN compares larger, and t is never -0 (a + pi = 0 is +0). */
    if (t.u < TP_TWO_PI_BITS) {
        r = t.f;
    } else if (t.f < 0x0p+0f && t.f > -TP_TWO_PI) {
        r = t.f + TP_TWO_PI;
    } else if (t.f >= TP_TWO_PI && t.f < 0x1p+1f * TP_TWO_PI) {
        r = t.f - TP_TWO_PI; /* exact (Sterbenz), equal to fmod */
    } else {
        r = tp_fmod_two_pi(t.f);
        if (r < 0x0p+0f) {
            r += TP_TWO_PI;
        }
    }
    return r - TP_PI;
}

/**
 * @brief sin(x) and cos(x) for |x| <= 8192, one shared range reduction.
 *
 * x = j pi/2 + r with a three-part Cody-Waite pi/2, Cephes' minimax polynomials on
 * [-pi/4, pi/4], chosen by j mod 4; see export/fastmath.py.
 * @param x argument in rad, |x| <= 8192
 * @param sin_x receives sin(x)
 * @param cos_x receives cos(x)
 */
static inline void tp_sincosf(float x, float *sin_x, float *cos_x)
{
    const float j = (x * 0x1.45f306p-1f + TP_ROUND_MAGIC) - TP_ROUND_MAGIC; /* x 2/pi */
    float r = TP_MADD(j, -0x1.92p+0f, x);      /* pi/2 = 1.5703125 */
    float z;
    float s;
    float c;
    float t;
    uint32_t q;

    r = TP_MADD(j, -0x1.fb4p-12f, r);          /*      + 4.8375129699707031e-4 */
    r = TP_MADD(j, -0x1.4442d2p-24f, r);       /*      + 7.5497899548918822e-8 */
    q = (uint32_t)(int32_t)j;
    z = r * r;
    s = TP_MADD(z, -0x1.9943f2p-13f, 0x1.11073cp-7f); /* Cephes sinf */
    s = TP_MADD(z, s, -0x1.555546p-3f);
    s = TP_MADD(r * z, s, r);
    c = TP_MADD(z, 0x1.99eb9cp-16f, -0x1.6c0c34p-10f); /* Cephes cosf */
    c = TP_MADD(z, c, 0x1.55554ap-5f);
    c = TP_MADD(z * z, c, TP_MADD(z, -0x1p-1f, 0x1p+0f));
    if ((q & 1u) != 0u) { /* odd quadrant: sin(x) = +-cos(r), cos(x) = -+sin(r) */
        t = s;
        s = c;
        c = -t;
    }
    if ((q & 2u) != 0u) {
        s = -s;
        c = -c;
    }
    *sin_x = s;
    *cos_x = c;
}

/**
 * @brief sin(x) for |x| <= 8192 (tp_sincosf's sine).
 * @param x argument in rad
 * @return sin(x)
 */
static inline float tp_sinf(float x)
{
    float s;
    float c;

    tp_sincosf(x, &s, &c);
    return s;
}

/**
 * @brief cos(x) for |x| <= 8192 (tp_sincosf's cosine).
 * @param x argument in rad
 * @return cos(x)
 */
static inline float tp_cosf(float x)
{
    float s;
    float c;

    tp_sincosf(x, &s, &c);
    return c;
}

/**
 * @brief exp(x) - 1 for x <= 0 (its callers: tanh), relative error 2e-7.
 * @param x argument, x <= 0
 * @return expm1(x); -1 below TP_EXP_CUTOFF
 */
static inline float tp_expm1f(float x)
{
    tp_bits_t t;
    tp_bits_t scale;
    float k;
    float r;
    float p;

    if (x < TP_EXP_CUTOFF) {
        return -0x1p+0f;
    }
    t.f = x * 0x1.715476p+0f + TP_ROUND_MAGIC; /* k = round(x / ln 2) in the low bits */
    k = t.f - TP_ROUND_MAGIC;
    scale.u = (t.u << 23) + 0x3f800000u;       /* 2^k: k + 127 in the exponent field */
    r = TP_MADD(k, -0x1.62e4p-1f, x);          /* ln 2 = 0.693145751953125 */
    r = TP_MADD(k, -0x1.7f7d1cp-20f, r);       /*      + 1.4286068203094173e-6 */
    p = TP_MADD(r, 0x1.6d7536p-10f, 0x1.12297ap-7f);
    p = TP_MADD(r, p, 0x1.5554acp-5f);
    p = TP_MADD(r, p, 0x1.5554acp-3f);
    p = TP_MADD(r, p, 0x1p-1f);
    p = TP_MADD(r * r, p, r);                  /* expm1(r) */
    return TP_MADD(scale.f, p, scale.f - 0x1p+0f); /* 2^k (1 + p) - 1, exact p when k = 0 */
}

/*
 * ELU's negative branch, exp(x) - 1 for -17.5 <= x <= 0, absolute error < 2e-7 (its result
 * only enters sums). k = round(x / ln 2) by the 1.5 * 2^23 rounding constant, r = x - k ln 2
 * (|r| <= 0.347), expm1(r) = r + r^2 q(r) with the cubic q evaluated as (c2 + c3 r) + r^2 (c4 +
 * c5 r), and 2^k (1 + expm1(r)) - 1. The constants travel as arguments (TP_ELU_K): on an ARM FPU
 * with FMA one VLDM per layer loads them into registers (TP_ELU_K_LOAD) and the body is the same
 * 15 instructions in inline asm, 2^k built in the FPU by one fixed-point VCVT; elsewhere the
 * plain C below, operation for operation the same (bit-identical results).
 */
/** @brief ELU's constants, in the order TP_ELU_K_LOAD and the asm read them. */
static const float tp_elu_k[12] = {
    0x1.8p+23f,       /* M: 1.5 * 2^23 */
    0x1.715476p+0f,   /* 1 / ln 2 */
    0x1.7fff02p+23f,  /* M - 127: t - (M - 127) = k + 127 */
    0x1.62e43p-1f,    /* ln 2 */
    0x1.fffdbep-2f, 0x1.55545p-3f, 0x1.573d6ap-5f, 0x1.126036p-7f, /* c2..c5 */
    0x1p+0f,
    0x1.8p+23f, 0x1.fffdbep-2f, 0x1.573d6ap-5f /* M, c2, c4 again: the asm's VLDM */
};

#if TP_ASM_FMA && !defined(__cplusplus)
/** @brief Declares ELU's constants as locals (in FPU registers, one VLDM per call site). */
#define TP_ELU_K_LOAD                                                                        \
    register float kM __asm__("s10");                                                          \
    register float kL __asm__("s11");                                                          \
    register float kM127 __asm__("s12");                                                       \
    register float kLN2 __asm__("s13");                                                        \
    register float kC2 __asm__("s14");                                                         \
    register float kC3 __asm__("s15");                                                         \
    register float kC4 __asm__("s28");                                                         \
    register float kC5 __asm__("s29");                                                         \
    register float kOne __asm__("s30");                                                        \
    __asm__("vldmia %[p], {s10-s15}"                                                           \
            : "=t"(kM), "=t"(kL), "=t"(kM127), "=t"(kLN2), "=t"(kC2), "=t"(kC3)               \
            : [p] "r"(tp_elu_k), "m"(*(const float (*)[6])tp_elu_k));                        \
    __asm__("vldmia %[p], {s28-s30}"                                                           \
            : "=t"(kC4), "=t"(kC5), "=t"(kOne)                                                 \
            : [p] "r"(tp_elu_k + 6), "m"(*(const float (*)[3])(tp_elu_k + 6)))
#else
#define TP_ELU_K_LOAD                                                                        \
    const float kM = tp_elu_k[0];                                                              \
    const float kL = tp_elu_k[1];                                                              \
    const float kM127 = tp_elu_k[2];                                                           \
    const float kLN2 = tp_elu_k[3];                                                            \
    const float kC2 = tp_elu_k[4];                                                             \
    const float kC3 = tp_elu_k[5];                                                             \
    const float kC4 = tp_elu_k[6];                                                             \
    const float kC5 = tp_elu_k[7];                                                             \
    const float kOne = tp_elu_k[8]
#endif
/** @brief ELU's constants as arguments, after TP_ELU_K_LOAD. */
#define TP_ELU_K kM, kL, kM127, kLN2, kC2, kC3, kC4, kC5, kOne
/** @brief ELU's constants as arguments, read from memory (no TP_ELU_K_LOAD needed). */
#define TP_ELU_K_C tp_elu_k[0], tp_elu_k[1], tp_elu_k[2], tp_elu_k[3], tp_elu_k[4], \
    tp_elu_k[5], tp_elu_k[6], tp_elu_k[7], tp_elu_k[8]

/**
 * @brief ELU's negative branch: exp(x) - 1 for -17.5 <= x <= 0, absolute error < 2e-7.
 * @param x argument in [-17.5, 0]
 * @param kM,kL,kM127,kLN2,kC2,kC3,kC4,kC5,kOne the constants, passed as TP_ELU_K
 * @return expm1(x)
 */
static inline float tp_elu_neg(float x, float kM, float kL, float kM127, float kLN2, float kC2,
    float kC3, float kC4, float kC5, float kOne)
{
#if TP_ASM_FMA && !defined(__cplusplus)
    register float r __asm__("s16") = x; /* where the VLDM rows leave the sum: no move */
    float k;

    (void)kC2; /* the constants that fma overwrites come in by one VLDM (1 instruction, */
    (void)kC4; /* 4 cycles, for 3 register moves) */
    __asm__("vldmia %[kp], {s17-s19}\n\t"       /* s17 = M, s18 = c2, s19 = c4 */
            "vfma.f32 s17, %[r], %[L]\n\t"       /* t = x / ln 2 + M: k in the low bits */
            "vsub.f32 %[k], s17, %[M]\n\t"       /* k */
            "vsub.f32 s17, s17, %[M127]\n\t"     /* k + 127 */
            "vfms.f32 %[r], %[k], %[LN2]\n\t"    /* r = x - k ln 2 */
            "vcvt.u32.f32 s17, s17, #23\n\t"     /* (k + 127) << 23: the bits of 2^k */
            "vmul.f32 %[k], %[r], %[r]\n\t"      /* r^2 */
            "vfma.f32 s18, %[r], %[C3]\n\t"      /* c2 + c3 r */
            "vfma.f32 s19, %[r], %[C5]\n\t"      /* c4 + c5 r */
            "vfma.f32 s18, %[k], s19\n\t"        /* q(r) */
            "vfma.f32 %[r], %[k], s18\n\t"       /* expm1(r) */
            "vfma.f32 s17, s17, %[r]\n\t"        /* 2^k (1 + expm1(r)) */
            "vsub.f32 %[r], s17, %[One]"
            : [r] "+&t"(r), [k] "=&t"(k)
            : [kp] "r"(tp_elu_k + 9), "m"(*(const float (*)[3])(tp_elu_k + 9)), [M] "t"(kM),
              [L] "t"(kL), [M127] "t"(kM127), [LN2] "t"(kLN2), [C3] "t"(kC3), [C5] "t"(kC5),
              [One] "t"(kOne)
            : "s17", "s18", "s19");
    return r;
#else
    tp_bits_t t;
    tp_bits_t s;
    float k;
    float r2;
    float a;
    float b;

    t.f = TP_MADD(x, kL, kM);
    k = t.f - kM;
    s.u = (uint32_t)(t.f - kM127) << 23; /* k + 127 in [101, 127]: an exact conversion */
    x = TP_MADD(k, -kLN2, x);
    r2 = x * x;
    a = TP_MADD(x, kC3, kC2);
    b = TP_MADD(x, kC5, kC4);
    a = TP_MADD(r2, b, a);
    x = TP_MADD(r2, a, x);
    return TP_MADD(s.f, x, s.f) - kOne;
#endif
}

/**
 * @brief ELU (alpha 1) with the tests in the integer unit.
 *
 * v > +0 (or a positive NaN) is itself, a value below TP_EXP_CUTOFF is -1 and a negative NaN
 * itself; the rest tp_elu_neg.
 * @param v pre-activation
 * @param kM,kL,kM127,kLN2,kC2,kC3,kC4,kC5,kOne the constants, passed as TP_ELU_K or TP_ELU_K_C
 * @return elu(v)
 */
static inline float tp_elu(float v, float kM, float kL, float kM127, float kLN2, float kC2,
    float kC3, float kC4, float kC5, float kOne)
{
    tp_bits_t b;

    b.f = v;
    if ((int32_t)b.u > 0) {
        return v;
    }
    if (b.u > TP_EXP_CUTOFF_BITS) {
        return (v != v) ? v : -0x1p+0f;
    }
    return tp_elu_neg(v, kM, kL, kM127, kLN2, kC2, kC3, kC4, kC5, kOne);
}

/**
 * @brief tanh(x) = -e / (e + 2) with e = expm1(-2|x|), sign restored.
 * @param x any value (NaN stays NaN)
 * @return tanh(x); +-1 beyond TP_TANH_SATURATION
 */
static inline float tp_tanhf(float x)
{
    const float a = x < 0x0p+0f ? -x : x;
    float t;

    if (a > TP_TANH_SATURATION) {
        t = 0x1p+0f;
    } else if (a <= TP_TANH_SATURATION) {
        const float e = tp_expm1f(-0x1p+1f * a);
        t = -e / (e + 0x1p+1f);
    } else {
        return x; /* NaN */
    }
    return x < 0x0p+0f ? -t : t;
}

/**
 * @brief ReLU, NaN passing through as in torch.
 * @param v pre-activation
 * @return max(v, 0)
 */
static inline float tp_relu(float v)
{
    return (v < 0x0p+0f) ? 0x0p+0f : v;
}

/**
 * @brief Whether all n values are finite.
 *
 * v - v is 0 for finite v and NaN for NaN and +-Inf, and a NaN anywhere makes the sum NaN
 * (IEEE 754; do not build with -ffast-math).
 * @param v the values
 * @param n how many
 * @return 1 when all are finite, else 0
 */
static inline int tp_all_finite(const float *v, unsigned int n)
{
    float z = 0x0p+0f;
    unsigned int k;

    for (k = 0u; k < n; ++k) {
        z += v[k] - v[k];
    }
    return z == 0x0p+0f;
}

/**
 * @brief The worse of a running worst difference and a new one (NaN counts as worst).
 * @param worst worst absolute difference so far
 * @param diff new difference
 * @return max(worst, |diff|), or NaN
 */
static inline float tp_worse(float worst, float diff)
{
    const float a = diff < 0x0p+0f ? -diff : diff;
    return (a > worst || a != a) ? a : worst;
}

#endif /* TINYPOLICY_RUNTIME_H */
