"""The runtime shared by every export: ``export/runtime/tinypolicy_runtime.h``, and what it holds.

The header is C99 (and C++17) source of its own, copied verbatim into every export directory
beside the model files; it carries ``TP_RUNTIME_VERSION``, which every model file checks.

Its single-precision approximations replace newlib's ``sinf``/``cosf``/``expm1f``/``tanhf``
(a cartpole step took 1351 Cortex-M4F instructions with those, well over the target) so that a
step fits the Cortex-M4F budget and the generated code needs no libm. Each is range reduction
plus a short polynomial; the measured maximum errors against double precision are checked by
``tests/export/test_export_fastmath.py`` over the stated ranges:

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
  registers loaded once per layer by VLDM (TP_ELU_K_LOAD in the model code, export/cgen.py);
  elsewhere plain C doing the same operations, so both give bit-identical results
  (checked by the cost report's -DTP_NO_VLDM build).
* tanh(x) = -e / (e + 2) with e = expm1(-2|x|), sign restored; |x| > 9.1 gives +-1.
"""
from __future__ import annotations

import re
from pathlib import Path

RUNTIME_NAME = "tinypolicy_runtime.h"
RUNTIME_PATH = Path(__file__).with_name("runtime") / RUNTIME_NAME

PROVIDES = {"sinf": "tp_sinf", "cosf": "tp_cosf", "expm1f": "tp_expm1f", "tanhf": "tp_tanhf"}
"""libm name -> the runtime's approximation"""


def runtime_text() -> str:
    """The runtime header, as every export carries it."""
    return RUNTIME_PATH.read_text()


def runtime_version(text: str | None = None) -> int:
    """``TP_RUNTIME_VERSION`` of the runtime header (of ``text`` if given).

    >>> runtime_version("#define TP_RUNTIME_VERSION 7")
    7
    """
    m = re.search(r"^#define TP_RUNTIME_VERSION (\d+)$", runtime_text() if text is None else text,
                  re.M)
    if m is None:
        raise ValueError(f"{RUNTIME_NAME}: no TP_RUNTIME_VERSION")
    return int(m.group(1))
