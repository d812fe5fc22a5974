"""The runtime's C approximations (tinypolicy_runtime.h) of sin, cos, expm1, tanh, ELU and the
angle wrap against double precision."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
import torch

from export.deployable import wrap_angle_f32
from export.fastmath import RUNTIME_NAME, RUNTIME_PATH
from export.measure.target import WARNINGS

DRIVER = r"""
#include <stdio.h>
#include "tinypolicy_runtime.h"
int main(int argc, char **argv)
{
    FILE *f = fopen(argv[1], "rb");
    FILE *g = fopen(argv[2], "wb");
    float x, y[6];
    (void)argc;
    while (fread(&x, 4, 1, f) == 1) {
        tp_sincosf(x, &y[0], &y[1]);
        y[2] = x <= 0.0f ? tp_expm1f(x) : 0.0f;
        y[3] = tp_tanhf(x);
        y[4] = tp_wrap_angle(x);
        y[5] = tp_elu(x, TP_ELU_K_C);
        fwrite(y, 4, 6, g);
    }
    fclose(f);
    fclose(g);
    return 0;
}
"""


@pytest.fixture(scope="module")
def evaluate(tmp_path_factory):
    d = tmp_path_factory.mktemp("fastmath")
    (d / RUNTIME_NAME).write_text(RUNTIME_PATH.read_text())
    (d / "t.c").write_text(DRIVER)
    subprocess.run(["cc", "-O2", *WARNINGS, "t.c", "-o", "t"], cwd=d, check=True)

    def run(x: np.ndarray) -> np.ndarray:
        x.astype(np.float32).tofile(d / "in")
        subprocess.run([str(d / "t"), str(d / "in"), str(d / "out")], check=True)
        return np.fromfile(d / "out", np.float32).reshape(-1, 6).astype(np.float64)

    return run


def _grid(lo, hi, n=200001, seed=0):
    rng = np.random.default_rng(seed)
    return np.concatenate([np.linspace(lo, hi, n), rng.uniform(lo, hi, n)]).astype(np.float32)


@pytest.mark.parametrize("lo,hi,bound", [(-np.pi, np.pi, 2e-7), (-8192, 8192, 6e-7)])
def test_sin_cos_absolute_error(evaluate, lo, hi, bound):
    """sin and cos within the bound documented in export/fastmath.py (absolute error)."""
    x = _grid(lo, hi)
    y, xd = evaluate(x), x.astype(np.float64)
    assert np.abs(y[:, 0] - np.sin(xd)).max() < bound
    assert np.abs(y[:, 1] - np.cos(xd)).max() < bound


def test_expm1_error(evaluate):
    """expm1 on [-20, 0] and near 0: relative error < 2e-7, absolute < 6e-8."""
    x = np.concatenate([_grid(-20, 0), _grid(-1e-3, 0), [-0.0, -1e-30, -17.49, -17.51, -1e4]])
    y, xd = evaluate(x.astype(np.float32)), x.astype(np.float32).astype(np.float64)
    ref = np.expm1(xd)
    assert np.abs(y[:, 2] - ref).max() < 6e-8
    nz = ref != 0
    assert (np.abs(y[nz, 2] - ref[nz]) / np.abs(ref[nz])).max() < 2e-7


def test_elu_error(evaluate):
    """ELU (the C that runs everywhere but on an ARM FPU, where the same operations are inline
    asm, bit for bit: test_export_report) on [-20, 0], near 0 and past the -17.5 cut-off:
    absolute error < 2e-7 against expm1; exact 0 at +-0, -1 far out and at -inf, x itself for
    x > 0, +inf and NaN of either sign."""
    x = np.concatenate([_grid(-20, 0), _grid(-1, 0), -np.logspace(-30, 1.3, 20001),
                        [-0.0, -17.49, -17.5, -17.51, -1e4, -np.inf]]).astype(np.float32)
    y = evaluate(x)[:, 5]
    assert np.abs(y - np.expm1(x.astype(np.float64))).max() < 2e-7
    assert y[-6] == 0 and y[-2] == -1 and y[-1] == -1
    nan = np.array([np.nan, -np.nan], np.float32)
    nan[1] = np.frombuffer(np.uint32(0xFFC00000).tobytes(), np.float32)[0]  # a negative NaN
    pos = np.concatenate([_grid(0, 50, 20001), [0.0, 1e-45, 3.4e38, np.inf], nan]).astype(np.float32)
    y = evaluate(pos)[:, 5]
    assert np.array_equal(y[:-2], pos[:-2].astype(np.float64)) and np.isnan(y[-2:]).all()


def test_tanh_error(evaluate):
    """tanh on [-12, 12]: absolute error < 2e-7, relative < 3e-7,
    and tanh(+-inf) = +-1, tanh(NaN) = NaN."""
    x = np.concatenate([_grid(-12, 12), [np.inf, -np.inf, np.nan]]).astype(np.float32)
    y = evaluate(x)
    ref = np.tanh(x[:-3].astype(np.float64))
    assert np.abs(y[:-3, 3] - ref).max() < 2e-7
    small = np.abs(ref) > 1e-30
    assert (np.abs(y[:-3, 3] - ref)[small] / np.abs(ref[small])).max() < 3e-7
    assert y[-3, 3] == 1 and y[-2, 3] == -1 and np.isnan(y[-1, 3])


def test_wrap_bit_exact_with_torch(evaluate):
    """The C wrap is bit for bit torch's float32 reference (export/deployable.py), from tiny
    angles through the wrap boundaries to +-3.4e38."""
    rng = np.random.default_rng(1)
    x = np.concatenate([_grid(-30, 30), rng.uniform(-1e6, 1e6, 10000),
                        10.0 ** rng.uniform(-40, 38.5, 10000) * rng.choice([-1, 1], 10000),
                        np.float32(np.pi) * np.arange(-8, 9)]).astype(np.float32)
    c = evaluate(x)[:, 4].astype(np.float32)
    t = wrap_angle_f32(torch.from_numpy(x)).numpy()
    assert np.array_equal(c.view(np.uint32), t.view(np.uint32))
