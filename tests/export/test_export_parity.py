"""The generated C and Eigen code against the deployable torch module (common/targets.py
PARITY_ATOL)."""
from __future__ import annotations

import re

import numpy as np
import pytest

from common.targets import PARITY_ATOL as TOL
from export import eigen
from export.deployable import ERR_INPUT_NONFINITE, OK
from export.pipeline import edge_states, input_ranges
from plants.systems import get_system

pytestmark = pytest.mark.slow  # the fixture run exported with its ARM cost report


def ulps(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance in units in the last place between float32 arrays."""
    def key(x):
        i = np.asarray(x, np.float32).view(np.int32).astype(np.int64)
        return np.where(i < 0, -(i & 0x7FFFFFFF), i)
    return np.abs(key(a) - key(b))


@pytest.fixture(scope="module")
def inputs():
    system = get_system("cartpole")
    lo, hi = input_ranges(system)
    rng = np.random.default_rng(123)
    state = rng.uniform(lo, hi, (3000, 4)).astype(np.float32)
    prev = rng.uniform(-1, 1, (3000, 1)).astype(np.float32)
    edges = edge_states(system)
    state = np.concatenate([state, edges, edges])
    prev = np.concatenate([prev, np.zeros((len(edges), 1)), np.ones((len(edges), 1))]
                          ).astype(np.float32)
    return state, prev


def test_c_matches_torch(cpolicy, deployable, inputs):
    """policy_act over 3000 seeded states in the declared ranges plus edge cases (zeros, range
    limits, wrap boundaries, huge, NaN/Inf): same status, |action| error <= 1e-5."""
    state, prev = inputs
    rc, action = cpolicy.act(state, prev)
    want, _, status = deployable.rollout_step(state, prev)
    assert np.array_equal(rc, status)
    err = np.abs(action - want)
    worst = int(err.argmax())
    assert err.max() <= TOL, (f"worst {err.max():.3g} ({ulps(action, want).ravel()[worst]} ulp) "
                              f"at state {state[worst]}, prev {prev[worst]}")
    assert np.isfinite(action).all()


def test_infer_matches_torch(cpolicy, deployable):
    """policy_infer (the bare network) over 2000 inputs in [-5, 5]: error <= 1e-5."""
    import torch

    x = np.random.default_rng(5).uniform(-5, 5, (2000, cpolicy.n_in)).astype(np.float32)
    rc, y = cpolicy.infer(x)
    with torch.no_grad():
        want = deployable.mlp(torch.from_numpy(x)).numpy()
    assert (rc == OK).all() and np.abs(y - want).max() <= TOL


def test_step_semantics(cpolicy, deployable):
    """policy_step: command = clipped action * 4 N, prev_action feeds back the clipped action;
    a NaN state returns ERR_INPUT_NONFINITE, command 0, and resets prev_action to 0 (what was
    applied); init sets prev_action to 0."""
    cpolicy.reset()
    prev = np.zeros((1, 1), np.float32)
    for s in np.random.default_rng(9).uniform([-2, -3, -1, -3], [2, 3, 1, 3], (50, 4)):
        rc, cmd = cpolicy.step(s)
        a, c, _ = deployable.rollout_step(s[None].astype(np.float32), prev)
        assert rc == OK and abs(cmd[0] - c[0, 0]) <= 4 * TOL and abs(cmd[0]) <= 4.0
        assert np.allclose(cpolicy.prev_action, cmd / 4.0, atol=1e-7)
        prev = a
    rc, cmd = cpolicy.step([np.nan, 0, 0, 0])
    assert rc == ERR_INPUT_NONFINITE and cmd[0] == 0 and cpolicy.prev_action[0] == 0
    cpolicy.step([0.1, 0.1, 0.1, 0.1])
    cpolicy.reset()
    assert cpolicy.prev_action[0] == 0


def test_self_test_passes(cpolicy):
    """The embedded vectors replay within POLICY_SELF_TEST_TOL on the host build."""
    assert 0 <= cpolicy.self_test() < TOL


def test_eigen_matches_c(exported, cpolicy, inputs, tmp_path):
    """The Eigen variant, built with EIGEN_NO_MALLOC and assertions on, gives the C statuses
    and actions within 1e-5, and its own self-test passes."""
    state, prev = inputs
    exe = eigen.build_driver(exported.out_dir, tmp_path)
    worst, y, rc = eigen.run_driver(exe, np.concatenate([state, prev], axis=1))
    rc_c, a_c = cpolicy.act(state, prev)
    assert worst < TOL
    assert np.array_equal(rc, rc_c) and np.abs(y - a_c).max() <= TOL


def test_eigen_arm_build_has_no_heap(exported, tmp_path):
    """arm-none-eabi-g++ compiles the Eigen header with EIGEN_NO_MALLOC; the object needs no
    malloc, new or free."""
    info = eigen.arm_compile(exported.out_dir, tmp_path)
    assert not [s for s in info["undefined"] if re.search(r"malloc|free|_Zn|_Zd", s)], info





def test_fused_madd_host_build_equals_m4f_elf(exported, inputs, tmp_path):
    """-DTP_FUSED_MADD makes the host C compute what the Cortex-M4F computes (its VFMA
    fuses every multiply-add): policy_act of the M4F ELF under unicorn and of that host build
    agree bit for bit, status and action, on 400 of the parity inputs edge cases included (the
    pil tier's bit reference rests on this)."""
    import shutil

    from export.measure.cpolicy import CPolicy
    from export.measure.emulate import SCRATCH, Machine
    from export.measure.target import TARGETS, build

    if shutil.which("arm-none-eabi-gcc") is None:
        pytest.skip("arm-none-eabi-gcc not installed")
    state, prev = inputs
    idx = np.concatenate([np.arange(300), np.arange(len(state) - 100, len(state))])
    fused = CPolicy.build(exported.out_dir, defines=("TP_FUSED_MADD",))
    rc, want = fused.act(state[idx], prev[idx])
    m4 = build(exported.out_dir, tmp_path, TARGETS["cortex-m4f"], "policy", True)
    m = Machine(m4.boot_elf, TARGETS["cortex-m4f"])
    got, got_rc = [], []
    for i in idx:
        m.write_floats(SCRATCH + 0x100, state[i])
        m.write_floats(SCRATCH + 0x180, prev[i])
        call = m.call("policy_act", SCRATCH + 0x100, SCRATCH + 0x180, SCRATCH + 0x200)
        got.append(m.read_floats(SCRATCH + 0x200, 1))
        got_rc.append(Machine.signed(call.r0))
    got = np.array(got, dtype=np.float32)
    assert np.array_equal(np.asarray(got_rc), np.asarray(rc).ravel())
    same = got.view(np.uint32) == np.asarray(want, np.float32).reshape(got.shape).view(np.uint32)
    first = state[idx][~same.ravel()][:1]
    assert same.all(), f"{(~same).sum()} of {len(idx)} differ, first at state {first}"
