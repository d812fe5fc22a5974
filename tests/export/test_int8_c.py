"""The generated int8 C (export/cgen_int8.py + export/runtime/tinypolicy_int8.h) equals the
numpy int64 reference (export/quantize.py) bit for bit on the host."""
import ctypes
import subprocess
from pathlib import Path

import numpy as np
import pytest

from export import cgen_int8, quantize as qz
from export.network import OutputStage

from export.int8_cost import int8_source, random_network

RUNTIME = cgen_int8.RUNTIME.parent


def build(tmp_path: Path, q: qz.QuantizedNetwork, cc: str = "gcc") -> ctypes.CDLL:
    (tmp_path / "t.c").write_text(int8_source(q))
    lib = tmp_path / f"libt_{cc}.so"
    res = subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2",
                          "-Wconversion", "-Wdouble-promotion",
                          "-ffp-contract=off", "-fPIC", "-shared", f"-I{RUNTIME}",
                          str(tmp_path / "t.c"), "-o", str(lib)], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    return ctypes.CDLL(str(lib))


def run(lib, fn, x, out_dtype, n_out):
    x = np.ascontiguousarray(x)
    out = np.zeros((len(x), n_out), dtype=out_dtype)
    getattr(lib, fn)(x.ctypes.data_as(ctypes.c_void_p), out.ctypes.data_as(ctypes.c_void_p),
                     ctypes.c_uint(len(x)))
    return out


@pytest.mark.parametrize("cc", ["gcc", "clang"])
@pytest.mark.parametrize("sizes,activation,output_stage", [
    ([7, 14, 1], "elu", False), ([48, 128, 128, 12], "elu", False),
    ([10, 32, 32, 4], "tanh", True), ([10, 16, 3], "relu", True)])
def test_c_equals_the_integer_reference(tmp_path, cc, sizes, activation, output_stage):
    net = random_network(sizes, activation)
    if output_stage:
        n = sizes[-1]
        net = type(net)(net.layers, net.input_stage, OutputStage(
            np.full(n, 2.0, np.float32), np.full(n, 0.25, np.float32),
            np.full(n, -1.5, np.float32), np.full(n, 1.5, np.float32)))
    rng = np.random.default_rng(6)
    st = net.input_stage
    calib = st.mean + rng.normal(size=(1000, sizes[0])) / st.inv_std
    q = qz.quantize(net, qz.calibrate(net, calib))
    lib = build(tmp_path, q, cc)
    # the integer part on every kind of int8 input, the extremes included
    qin = rng.integers(-128, 128, size=(2000, sizes[0])).astype(np.int8)
    qin[0], qin[1] = -128, 127
    np.testing.assert_array_equal(run(lib, "t_run_q", qin, np.int32, sizes[-1]),
                                  q.forward_int(qin.astype(np.int64)))
    # the float path: states like the calibration's, far outside it, and exact .5 roundings
    x = np.concatenate([st.mean + rng.normal(size=(2000, sizes[0])) / st.inv_std,
                        st.mean + 50 * rng.normal(size=(200, sizes[0])) / st.inv_std]).astype(np.float32)
    got = run(lib, "t_run", x, np.float32, sizes[-1])
    np.testing.assert_array_equal(got.view(np.uint32), q.forward(x).view(np.uint32))


def test_input_map_on_edge_values_in_c_and_numpy(tmp_path):
    net = random_network([3, 4, 1])
    q = qz.quantize(net, qz.calibrate(net, np.random.default_rng(0).normal(size=(100, 3))))
    steps = (np.arange(-300, 300) + 0.5) * q.input.scale  # half-way values of the int8 grid
    special = np.array([0.0, -0.0, 1e-45, -1e-45, 1e-38, 3e38, -3e38, 1e-3, -1e-3, 65504.0])
    x = np.repeat(np.concatenate([steps, special])[:, None], 3, axis=1).astype(np.float32)
    got = run(build(tmp_path, q), "t_run", x, np.float32, 1)
    np.testing.assert_array_equal(got.view(np.uint32), q.forward(x).view(np.uint32))


def test_requantisation_kernel_in_c_equals_numpy_for_every_shift(tmp_path):
    """tp_q_requantize on the host against the reference, multipliers below and above 1."""
    src = "\n".join(['#include <stdint.h>', '#include "tinypolicy_int8.h"',
                     "void t_requant(const int32_t *acc, const int32_t *m0, const int32_t *shift,"
                     " int32_t *out, unsigned n);",
                     "void t_requant(const int32_t *acc, const int32_t *m0, const int32_t *shift,"
                     " int32_t *out, unsigned n) { unsigned i;",
                     "  for (i = 0u; i < n; ++i) { out[i] = tp_q_requantize(acc[i], m0[i], shift[i]); } }",
                     ""])
    (tmp_path / "k.c").write_text(src)
    res = subprocess.run(["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2",
                          "-fPIC", "-shared", f"-I{RUNTIME}", str(tmp_path / "k.c"), "-o",
                          str(tmp_path / "k.so")], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    lib = ctypes.CDLL(str(tmp_path / "k.so"))
    rng = np.random.default_rng(10)
    n = 20000
    acc = np.concatenate([rng.integers(-2**31, 2**31, n - 4), [-2**31, 2**31 - 1, 0, -1]]).astype(np.int32)
    real = np.exp(rng.uniform(np.log(1e-9), np.log(300.0), n))
    m0, shift = qz.quantize_multiplier(real)
    args = [np.ascontiguousarray(v.astype(np.int32)) for v in (acc, m0, shift)]
    out = np.zeros(n, np.int32)
    lib.t_requant(*[a.ctypes.data_as(ctypes.c_void_p) for a in args],
                  out.ctypes.data_as(ctypes.c_void_p), ctypes.c_uint(n))
    assert (shift > 0).any() and (shift < 0).any()
    np.testing.assert_array_equal(out, qz.multiply_by_quantized_multiplier(
        acc.astype(np.int64), m0, shift))
