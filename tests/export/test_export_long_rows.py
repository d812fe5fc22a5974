"""Layers of more than 16 inputs (export.cgen._long_layer_code: units in groups, inputs and
weights by VLDM on the M4F, loops over the group elsewhere): parity with torch, and the same
bits on every build (each unit's sum is the same chain of multiply-adds whatever the layout)."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from common.targets import PARITY_ATOL
from export.measure.cpolicy import CPolicy
from export.measure.emulate import SCRATCH, Machine
from export.network import make_network
from export.pipeline import export
from export.sources import Source
from export.measure.target import TARGETS, build

pytestmark = pytest.mark.slow  # ARM builds and emulation

NETS = {
    # partial groups (21 = 8 + 8 + 5, 9 = 8 + 1), an odd row (37: a one-input step), ELU
    "37-21-9-elu": ((37, 21, 9), "elu"),
    # a long layer fused with a 2-output last layer, tanh
    "40-24-2-tanh": ((40, 24, 2), "tanh"),
    # the issue-14 size, ELU
    "48-128-128-12-elu": ((48, 128, 128, 12), "elu"),
}


def _source(sizes, act, seed=3) -> Source:
    rng = np.random.default_rng(seed)
    layers = [(rng.normal(0, 1.5 / np.sqrt(i), (o, i)), rng.normal(0, 0.5, o),
               act if k < len(sizes) - 2 else "none")
              for k, (i, o) in enumerate(zip(sizes[:-1], sizes[1:]))]
    return Source("long", make_network(layers, "long"), Path("long.pt"), "0" * 64, 1, 1,
                  kind="torch-module")


@pytest.fixture(scope="module", params=list(NETS))
def case(request, tmp_path_factory):
    sizes, act = NETS[request.param]
    src = _source(sizes, act)
    ex = export(src, tmp_path_factory.mktemp(request.param) / "ex", cost=False)
    return src, ex.out_dir


def test_long_rows_match_torch(case):
    """The host C against torch in float64 on 2000 inputs, both ELU branches and tanh's range
    exercised, within the project's parity tolerance."""
    src, out_dir = case
    x = np.random.default_rng(0).uniform(-3, 3, (2000, src.network.n_in)).astype(np.float32)
    rc, got = CPolicy.build(out_dir).infer(x)
    with torch.no_grad():
        want = src.network.to_torch().double()(torch.from_numpy(x).double()).numpy()
    assert (rc == 0).all()
    assert np.abs(got - want).max() <= PARITY_ATOL


def test_long_rows_same_bits_on_m4f_and_host(case, tmp_path):
    """The M4F ELF (VLDM loads) computes bit for bit what the M4F plain-C build (TP_NO_VLDM)
    and the host build with TP_FUSED_MADD compute: the group layout changes no sum."""
    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    src, out_dir = case
    n_in, n_out = src.network.n_in, src.network.n_out
    x = np.random.default_rng(1).uniform(-3, 3, (24, n_in)).astype(np.float32)
    _, want = CPolicy.build(out_dir, defines=("TP_FUSED_MADD",)).infer(x)
    target = TARGETS["cortex-m4f"]
    for defines in ((), ("TP_NO_VLDM",)):
        b = build(out_dir, tmp_path / "_".join(defines or ("vldm",)), target, "policy", False,
                  defines)
        m = Machine(b.elf, target)
        got = []
        for row in x:
            m.write_floats(SCRATCH, row)
            m.call("policy_infer", SCRATCH, SCRATCH + 4 * (n_in + 8))
            got.append(m.read_floats(SCRATCH + 4 * (n_in + 8), n_out))
        got = np.array(got, np.float32)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), defines
