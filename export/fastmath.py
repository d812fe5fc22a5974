"""Single-precision approximations of the math the policy needs, as C99 source text.

They replace newlib's ``sinf``/``cosf``/``expm1f``/``tanhf`` (1351 instructions per cartpole
step with those, see NOTES.md) so that a step fits the Cortex-M4F budget and the generated code
needs no libm. Each is range reduction plus a short polynomial; the measured maximum errors
against double precision are checked by ``tests/export/test_fastmath.py`` over the stated ranges:

========================  ================================  ===============================
function                  range tested                      max error (tested bound)
========================  ================================  ===============================
``sinf``, ``cosf``        \\|x\\| <= 8192 (wrapped angles:     2e-7 absolute (|x| <= pi),
                          \\|x\\| <= pi)                       6e-7 absolute (|x| <= 8192)
``expm1f``                x <= 0 (tanh only calls it        2e-7 relative, 6e-8 absolute
                          with x <= 0)
``elu_neg`` (expm1 for    x <= 0                            2e-7 absolute
ELU's negative branch)
``tanhf``                 all finite x                      3e-7 relative, 2e-7 absolute
========================  ================================  ===============================

* sin/cos: x = j pi/2 + r with a three-part Cody-Waite pi/2 (exact products for |j| < 2^12),
  then Cephes' minimax polynomials for sin and cos on [-pi/4, pi/4], chosen by j mod 4. Beyond
  |x| = 8192 the reduction loses bits; the policy only feeds it wrapped angles.
* expm1: x = k ln 2 + r, |r| <= ln2/2, expm1(r) = r + r^2 q(r) with q of degree 4 fitted for
  relative error (1.6e-8 in exact arithmetic), 2^k built from the bits of the rounding sum, and
  expm1(x) = 2^k p + (2^k - 1): for k = 0 that is p exactly, so tiny |x| keeps its relative
  accuracy.
* elu_neg: the same reduction with a one-part ln 2 and degree 5 instead of 6, the cubic
  evaluated as (c2 + c3 r) + r^2 (c4 + c5 r). ELU's output only ever enters the next layer's
  sums, where an absolute error is what counts (2e-7 per unit, against the 1e-5 parity target);
  the result is fma(2^k, p, 2^k) - 1 (near 0 that loses relative, not absolute, accuracy).
  ``elu`` tests the sign and the -17.5 cut-off on the float's bits in the integer unit (2
  instructions for a negative unit instead of 6). On an ARM FPU with FMA the body is inline asm:
  2^k by one fixed-point VCVT of k + 127 (no core-register round trip), the constants in
  registers loaded once per layer by VLDM, 12 + 1 VLDM instructions (export/cgen.py);
  elsewhere plain C doing the same operations, so both give bit-identical results
  (checked by the cost report's -DPOLICY_NO_VLDM build).
* tanh(x) = -e / (e + 2) with e = expm1(-2|x|), sign restored; |x| > 9.1 gives +-1.

``PFX_`` in the text is replaced by the module prefix (``policy_``).
"""
from __future__ import annotations

PROVIDES = ("sinf", "cosf", "expm1f", "tanhf")
"""libm names that the approximations replace"""

COMMON = r"""
/* Bit access to a float; union punning is defined behaviour in C99 (6.5.2.3, footnote 82). */
typedef union {
    float f;
    uint32_t u;
} PFX_bits_t;

/* a * b + c, fused where the FPU has it (one instruction, one rounding). GCC needs the builtin
 * (ISO C modes turn contraction off); clang contracts under the pragma (its builtin would call
 * libm's fmaf on bare metal). Without an FMA unit it is a plain multiply-add. Define
 * PFXU_FUSED_MADD to fuse on any compiler and target (libm's fmaf where there is no FMA unit):
 * a host build that computes bit for bit what an FMA target computes (the SIL's pil tier). */
#if defined(PFXU_FUSED_MADD)
#define PFX_MADD(a, b, c) __builtin_fmaf((a), (b), (c))
#elif defined(__clang__)
#pragma STDC FP_CONTRACT ON
#define PFX_MADD(a, b, c) ((a) * (b) + (c))
#elif defined(__GNUC__) && defined(__ARM_FEATURE_FMA)
#define PFX_MADD(a, b, c) __builtin_fmaf((a), (b), (c))
#else
#define PFX_MADD(a, b, c) ((a) * (b) + (c))
#endif

/* GCC and clang never merge float loads into one VLDM, and never build 2^k in the FPU: on an ARM
 * FPU the weight rows are loaded by one VLDM each and ELU's exp is inline asm (export/cgen.py,
 * below). Values and arithmetic are the same either way, so both give bit-identical results.
 * Define PFXU_NO_VLDM to build the plain C everywhere. */
#if defined(__GNUC__) && defined(__ARM_FP) && ((__ARM_FP & 4) != 0) && !defined(PFXU_NO_VLDM)
#define PFXU_VLDM 1
#else
#define PFXU_VLDM 0
#endif
#if PFXU_VLDM && defined(__ARM_FEATURE_FMA)
#define PFXU_ASM_FMA 1
#else
#define PFXU_ASM_FMA 0
#endif

#define PFX_PI 0x1.921fb6p+1f     /* pi rounded to float */
#define PFX_TWO_PI 0x1.921fb6p+2f /* 2 pi rounded to float, bits 0x40c90fdb */
"""

WRAP = r"""
/* Exact fmod(x, PFX_TWO_PI) for finite |x| > PFX_TWO_PI (bit-serial long division, as musl's
 * fmodf: at most 126 + 23 iterations, no libm). The sign is that of x. */
static float PFX_fmod_two_pi(float x)
{
    PFX_bits_t v;
    const uint32_t my = 0x00c90fdbu; /* mantissa of PFX_TWO_PI with the implicit bit */
    const int32_t ey = 0x81;         /* its biased exponent */
    uint32_t sign;
    uint32_t m;
    int32_t ex;

    v.f = x;
    sign = v.u & 0x80000000u;
    ex = (int32_t)((v.u >> 23) & 0xffu);
    m = (v.u & 0x007fffffu) | 0x00800000u;
    for (; ex > ey; --ex) {
        if (m >= my) {
            m -= my;
        }
        m <<= 1;
    }
    if (m >= my) {
        m -= my;
    }
    if (m == 0u) {
        v.u = sign;
        return v.f;
    }
    while (m < 0x00800000u) { /* the result is normal: ex stays >= 0x81 - 23 */
        m <<= 1;
        --ex;
    }
    v.u = sign | ((uint32_t)ex << 23) | (m & 0x007fffffu);
    return v.f;
}

/* Angle wrapped to [-pi, pi): r = fmod(a + pi, 2 pi), plus 2 pi if r < 0, minus pi, all in
 * float. fmod is exact, so this is bit for bit the torch reference (export/deployable.py).
 * The common cases (|a| < 3 pi) cost at most two comparisons and two additions. */
static float PFX_wrap_angle(float a)
{
    PFX_bits_t t;
    float r;

    t.f = a + PFX_PI;
    /* 0 <= t < 2 pi in one unsigned compare: for t >= +0 the bits grow with the value, a
     * negative t (sign bit) or a NaN compares larger, and t is never -0 (a + pi = 0 is +0). */
    if (t.u < 0x40c90fdbu) {
        r = t.f;
    } else if (t.f < 0.0f && t.f > -PFX_TWO_PI) {
        r = t.f + PFX_TWO_PI;
    } else if (t.f >= PFX_TWO_PI && t.f < 2.0f * PFX_TWO_PI) {
        r = t.f - PFX_TWO_PI; /* exact (Sterbenz), equal to fmod */
    } else {
        r = PFX_fmod_two_pi(t.f);
        if (r < 0.0f) {
            r += PFX_TWO_PI;
        }
    }
    return r - PFX_PI;
}
"""

COMMON += r"""
/* Round to the nearest integer (ties to even) for |v| < 2^22, as a float. */
#define PFX_ROUND_MAGIC 0x1.8p+23f
"""

SINCOS = r"""
/* sin(x) and cos(x) for |x| <= 8192, one shared reduction; see export/fastmath.py. */
static void PFX_sincosf(float x, float *sin_x, float *cos_x)
{
    const float j = (x * 0x1.45f306p-1f + PFX_ROUND_MAGIC) - PFX_ROUND_MAGIC; /* x 2/pi */
    float r = PFX_MADD(j, -0x1.92p+0f, x);      /* pi/2 = 1.5703125 */
    float z;
    float s;
    float c;
    float t;
    uint32_t q;

    r = PFX_MADD(j, -0x1.fb4p-12f, r);          /*      + 4.8375129699707031e-4 */
    r = PFX_MADD(j, -0x1.4442d2p-24f, r);       /*      + 7.5497899548918822e-8 */
    q = (uint32_t)(int32_t)j;
    z = r * r;
    s = PFX_MADD(z, -0x1.9943f2p-13f, 0x1.11073cp-7f); /* Cephes sinf */
    s = PFX_MADD(z, s, -0x1.555546p-3f);
    s = PFX_MADD(r * z, s, r);
    c = PFX_MADD(z, 0x1.99eb9cp-16f, -0x1.6c0c34p-10f); /* Cephes cosf */
    c = PFX_MADD(z, c, 0x1.55554ap-5f);
    c = PFX_MADD(z * z, c, PFX_MADD(z, -0.5f, 1.0f));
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
"""

SINF = r"""
static float PFX_sinf(float x)
{
    float s;
    float c;

    PFX_sincosf(x, &s, &c);
    return s;
}

"""

COSF = r"""
static float PFX_cosf(float x)
{
    float s;
    float c;

    PFX_sincosf(x, &s, &c);
    return c;
}

"""

EXPM1F = r"""
/* exp(x) - 1 for x <= 0 (its callers: ELU, tanh); see export/fastmath.py. */
static float PFX_expm1f(float x)
{
    PFX_bits_t t;
    PFX_bits_t scale;
    float k;
    float r;
    float p;

    if (x < -17.5f) {
        return -1.0f; /* exp(x) < 2.6e-8 < half an ulp of 1 */
    }
    t.f = x * 0x1.715476p+0f + PFX_ROUND_MAGIC; /* k = round(x / ln 2) in the low bits */
    k = t.f - PFX_ROUND_MAGIC;
    scale.u = (t.u << 23) + 0x3f800000u;        /* 2^k: k + 127 in the exponent field */
    r = PFX_MADD(k, -0x1.62e4p-1f, x);          /* ln 2 = 0.693145751953125 */
    r = PFX_MADD(k, -0x1.7f7d1cp-20f, r);       /*      + 1.4286068203094173e-6 */
    p = PFX_MADD(r, 0x1.6d7536p-10f, 0x1.12297ap-7f);
    p = PFX_MADD(r, p, 0x1.5554acp-5f);
    p = PFX_MADD(r, p, 0x1.5554acp-3f);
    p = PFX_MADD(r, p, 0.5f);
    p = PFX_MADD(r * r, p, r);                  /* expm1(r) */
    return PFX_MADD(scale.f, p, scale.f - 1.0f); /* 2^k (1 + p) - 1, exact p when k = 0 */
}
"""

ELU_NEG = r"""
/* ELU's negative branch, exp(x) - 1 for -17.5 <= x <= 0, absolute error < 2e-7 (its result only
 * enters sums). k = round(x / ln 2) by the 1.5 * 2^23 rounding constant, r = x - k ln 2
 * (|r| <= 0.347), expm1(r) = r + r^2 q(r) with the cubic q evaluated as (c2 + c3 r) + r^2 (c4 +
 * c5 r), and 2^k (1 + expm1(r)) - 1. The constants travel as arguments (PFX_ELU_K): on an ARM FPU
 * with FMA one VLDM per layer loads them into registers (PFX_ELU_K_LOAD) and the body is the same
 * 15 instructions in inline asm, 2^k built in the FPU by one fixed-point VCVT; elsewhere the plain
 * C below, operation for operation the same (bit-identical results); see export/fastmath.py. */
static const float PFX_elu_k[12] = {
    0x1.8p+23f,       /* M: 1.5 * 2^23 */
    0x1.715476p+0f,   /* 1 / ln 2 */
    0x1.7fff02p+23f,  /* M - 127: t - (M - 127) = k + 127 */
    0x1.62e43p-1f,    /* ln 2 */
    0x1.fffdbep-2f, 0x1.55545p-3f, 0x1.573d6ap-5f, 0x1.126036p-7f, /* c2..c5 */
    0x1p+0f,
    0x1.8p+23f, 0x1.fffdbep-2f, 0x1.573d6ap-5f /* M, c2, c4 again: the asm's VLDM */
};

#if PFXU_ASM_FMA && !defined(__cplusplus)
#define PFX_ELU_K_LOAD                                                                        \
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
            : [p] "r"(PFX_elu_k), "m"(*(const float (*)[6])PFX_elu_k));                      \
    __asm__("vldmia %[p], {s28-s30}"                                                           \
            : "=t"(kC4), "=t"(kC5), "=t"(kOne)                                                 \
            : [p] "r"(PFX_elu_k + 6), "m"(*(const float (*)[3])(PFX_elu_k + 6)))
#else
#define PFX_ELU_K_LOAD                                                                        \
    const float kM = PFX_elu_k[0];                                                             \
    const float kL = PFX_elu_k[1];                                                             \
    const float kM127 = PFX_elu_k[2];                                                          \
    const float kLN2 = PFX_elu_k[3];                                                           \
    const float kC2 = PFX_elu_k[4];                                                            \
    const float kC3 = PFX_elu_k[5];                                                            \
    const float kC4 = PFX_elu_k[6];                                                            \
    const float kC5 = PFX_elu_k[7];                                                            \
    const float kOne = PFX_elu_k[8]
#endif
#define PFX_ELU_K kM, kL, kM127, kLN2, kC2, kC3, kC4, kC5, kOne
#define PFX_ELU_K_C PFX_elu_k[0], PFX_elu_k[1], PFX_elu_k[2], PFX_elu_k[3], PFX_elu_k[4], \
    PFX_elu_k[5], PFX_elu_k[6], PFX_elu_k[7], PFX_elu_k[8]

static float PFX_elu_neg(float x, float kM, float kL, float kM127, float kLN2, float kC2,
    float kC3, float kC4, float kC5, float kOne)
{
#if PFXU_ASM_FMA && !defined(__cplusplus)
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
            : [kp] "r"(PFX_elu_k + 9), "m"(*(const float (*)[3])(PFX_elu_k + 9)), [M] "t"(kM),
              [L] "t"(kL), [M127] "t"(kM127), [LN2] "t"(kLN2), [C3] "t"(kC3), [C5] "t"(kC5),
              [One] "t"(kOne)
            : "s17", "s18", "s19");
    return r;
#else
    PFX_bits_t t;
    PFX_bits_t s;
    float k;
    float r2;
    float a;
    float b;

    t.f = PFX_MADD(x, kL, kM);
    k = t.f - kM;
    s.u = (uint32_t)(t.f - kM127) << 23; /* k + 127 in [101, 127]: an exact conversion */
    x = PFX_MADD(k, -kLN2, x);
    r2 = x * x;
    a = PFX_MADD(x, kC3, kC2);
    b = PFX_MADD(x, kC5, kC4);
    a = PFX_MADD(r2, b, a);
    x = PFX_MADD(r2, a, x);
    return PFX_MADD(s.f, x, s.f) - kOne;
#endif
}

/* ELU (alpha 1) with the tests in the integer unit: v > +0 (or a positive NaN) is itself, a
 * value below -17.5 (exp < 2.6e-8) is -1 and a negative NaN itself; the rest PFX_elu_neg. */
static float PFX_elu(float v, float kM, float kL, float kM127, float kLN2, float kC2, float kC3,
    float kC4, float kC5, float kOne)
{
    PFX_bits_t b;

    b.f = v;
    if ((int32_t)b.u > 0) {
        return v;
    }
    if (b.u > 0xc18c0000u) { /* -17.5 */
        return (v != v) ? v : -1.0f;
    }
    return PFX_elu_neg(v, kM, kL, kM127, kLN2, kC2, kC3, kC4, kC5, kOne);
}
"""

TANHF = r"""
/* tanh(x) for all x; NaN stays NaN; see export/fastmath.py. */
static float PFX_tanhf(float x)
{
    const float a = x < 0.0f ? -x : x;
    float t;

    if (a > 9.1f) {
        t = 1.0f;
    } else if (a <= 9.1f) {
        const float e = PFX_expm1f(-2.0f * a);
        t = -e / (e + 2.0f);
    } else {
        return x; /* NaN */
    }
    return x < 0.0f ? -t : t;
}
"""


PIECES = {"wrap_angle": (WRAP, ()), "sincosf": (SINCOS, ()), "sinf": (SINF, ("sincosf",)),
          "cosf": (COSF, ("sincosf",)), "expm1f": (EXPM1F, ()), "elu_neg": (ELU_NEG, ()), "tanhf": (TANHF, ("expm1f",))}
"""piece -> (C text, pieces it needs); only what is used is emitted (-Wunused-function)"""


def c_source(prefix: str, needed: set[str]) -> str:
    """The helper functions named in ``needed`` (and their dependencies), for one prefix."""
    want = set(needed)
    for name in list(want):
        want.update(PIECES[name][1])
    text = COMMON + "".join(PIECES[n][0] for n in PIECES if n in want)
    return text.replace("PFXU_", prefix.upper() + "_").replace("PFX_", prefix + "_")
