"""The quadruped's augmentations (Table 3.2), rendered from their one sympy definition, against
MuJoCo itself: foot positions against ``site_xpos``, Jacobians against ``mj_jacSite``, the C
rendering against the numpy one, and the static force estimate against the contact forces."""
import subprocess

import mujoco
import numpy as np
import pytest

from plants.augment import numpy_function, render_c, select
from plants.batch_env import make_task
from plants.systems.quadruped import (AUG_INPUT_NAMES, AUG_SYMBOLS, JOINTS, LEGS, MJCF, Q0,
                                      Q_DEFAULT, QP0, QUADRUPED, TAU0, JumpTask)

N_CONFIGS = 3000
BOTH = select(QUADRUPED.augmentations, QUADRUPED.augmentation_groups, "both")
NAMES = [a.name for a in BOTH]
UNSCALED = numpy_function(AUG_SYMBOLS, BOTH)
N_IN = len(AUG_INPUT_NAMES)
SCALES = np.array([a.scale for a in BOTH])


def _augment(state: np.ndarray) -> dict[str, np.ndarray]:
    out = UNSCALED(state) / SCALES
    return {n: out[:, i] for i, n in enumerate(NAMES)}


def _random_configs(rng, n):
    """Random base poses and joint angles over (and past) the joint ranges."""
    model = mujoco.MjModel.from_xml_path(str(MJCF))
    qpos = np.zeros((n, model.nq))
    qpos[:, :3] = rng.normal(0, 1, (n, 3))
    quat = rng.normal(size=(n, 4))
    qpos[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qpos[:, 7:] = rng.uniform(-3.0, 3.0, (n, 12))
    return model, qpos


def test_forward_kinematics_and_jacobians_equal_mujoco_over_random_configurations():
    """Over 3000 random configurations: the rendered foot positions equal MuJoCo's foot sites in
    the base frame, and the rendered 3x3 foot Jacobians equal mj_jacSite's leg columns rotated
    into the base frame, both to 1e-6 (and q_prev gives the same FK through its own symbols)."""
    rng = np.random.default_rng(0)
    model, qpos = _random_configs(rng, N_CONFIGS)
    data = mujoco.MjData(model)
    state = np.zeros((N_CONFIGS, N_IN))
    state[:, Q0:Q0 + 12] = qpos[:, 7:]
    state[:, QP0:QP0 + 12] = qpos[:, 7:]
    aug = _augment(state)
    sites = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{leg}_foot") for leg in LEGS]
    jac = np.zeros((3, model.nv))
    err_p = err_j = 0.0
    for k in range(N_CONFIGS):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        rot = data.xmat[1].reshape(3, 3)
        for i, (leg, sid) in enumerate(zip(LEGS, sites)):
            want = rot.T @ (data.site_xpos[sid] - data.xpos[1])
            for c, axis in enumerate("xyz"):
                err_p = max(err_p, abs(aug[f"foot_{leg}_{axis}"][k] - want[c]),
                            abs(aug[f"foot_prev_{leg}_{axis}"][k] - want[c]))
            mujoco.mj_jacSite(model, data, jac, None, sid)
            want_j = (rot.T @ jac)[:, 6 + 3 * i: 9 + 3 * i]
            got_j = np.array([[aug[f"jac_{leg}_{r}{c}"][k] for c in range(3)] for r in range(3)])
            err_j = max(err_j, np.abs(got_j - want_j).max())
    assert err_p < 1e-6 and err_j < 1e-6, (err_p, err_j)


def test_sin_cos_entries_are_of_the_joint_angles():
    q = np.random.default_rng(1).uniform(-3, 3, (50, 12))
    state = np.zeros((50, N_IN))
    state[:, Q0:Q0 + 12] = q
    aug = _augment(state)
    for i, j in enumerate(JOINTS):
        np.testing.assert_allclose(aug[f"sin_q_{j}"], np.sin(q[:, i]), atol=1e-12)
        np.testing.assert_allclose(aug[f"cos_q_{j}"], np.cos(q[:, i]), atol=1e-12)


def _c_program(tmp_path):
    names = [f"s{i}" for i in range(N_IN)]
    r = render_c(AUG_SYMBOLS, names, BOTH)
    body = [f"  const float {n} = in[{i}];" for i, n in enumerate(names)]
    body += [f"  const float {n} = {e};" for n, e in r.temporaries]
    body += [f"  out[{i}] = {e};" for i, (_, e) in enumerate(r.outputs)]
    src = tmp_path / "aug.c"
    src.write_text(
        "#include <math.h>\n#include <stdio.h>\n"
        "#pragma GCC diagnostic ignored \"-Wunused-variable\"\n"
        f"static void augment(const float *in, float *out) {{\n" + "\n".join(body) + "\n}\n"
        f"int main(void) {{ float in[{len(names)}], out[{len(BOTH)}];\n"
        f"  while (fread(in, sizeof in, 1, stdin) == 1) {{ augment(in, out);\n"
        "    fwrite(out, sizeof out, 1, stdout); }\n  return 0; }\n")
    exe = tmp_path / "aug"
    subprocess.run(["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", str(src), "-o", str(exe),
                    "-lm"], check=True)
    return exe


def test_c_rendering_equals_numpy_to_float32_rounding(tmp_path):
    """The C99 single-precision rendering against the float64 numpy rendering, on states with
    joint angles over their ranges and torques up to the motor limits: each entry agrees to a
    few float32 ulps of the magnitudes it is computed from (the force estimate divides by
    det(J)^2, so its inputs' rounding is amplified by its condition; it gets a looser bound)."""
    rng = np.random.default_rng(2)
    n = 2000
    state = np.zeros((n, N_IN))
    state[:, Q0:Q0 + 12] = Q_DEFAULT + rng.uniform(-1.0, 1.0, (n, 12))
    state[:, QP0:QP0 + 12] = state[:, Q0:Q0 + 12] + rng.normal(0, 0.05, (n, 12))
    state[:, TAU0:TAU0 + 12] = rng.uniform(-18, 18, (n, 12))
    state = state.astype(np.float32)
    want = UNSCALED(state.astype(np.float64))
    exe = _c_program(tmp_path)
    out = subprocess.run([str(exe)], input=state.tobytes(), capture_output=True, check=True).stdout
    got = np.frombuffer(out, dtype=np.float32).reshape(n, len(BOTH)).astype(np.float64)
    grf = np.array([nm.startswith("grf_sq") for nm in NAMES])
    rel = np.abs(got - want) / np.maximum(np.abs(want), 1.0)
    assert rel[:, ~grf].max() < 2e-6, NAMES[int(np.argmax(rel[:, ~grf].max(0)))]
    assert rel[:, grf].max() < 1e-3


def test_static_force_estimate_matches_mujoco_contact_forces_when_standing():
    """Standing still in the default pose (2 s settled, no pushes): the estimate from the joint
    torques through the foot Jacobian, ||J^-T tau||, is within 15% of the norm of MuJoCo's net
    contact force on each foot (the rest is the legs' own weight, which the estimate neglects)."""
    task = make_task(QUADRUPED, 4, "both", seed=0, nthread=1, noise=False)
    assert isinstance(task, JumpTask)
    init = np.tile(np.concatenate([[0.5, 0.31], Q_DEFAULT]), (4, 1))
    task.reset(initial_state=init)
    task._push_every = 10**9
    for _ in range(200):
        task._ctrl[:] = Q_DEFAULT
        task.batch.step(nstep=5)
    task.batch.step(nstep=1)
    aug_in = np.concatenate([task.state(), task.state()[:, Q0:Q0 + 12]], 1)
    est = np.sqrt(UNSCALED(aug_in)[:, [NAMES.index(f"grf_sq_{leg}") for leg in LEGS]] / 1e-3)
    sens = task._sensordata
    true = np.stack([np.linalg.norm(sens[:, a + 1:a + 4], axis=1) for a in task._grf], 1)
    assert (true > 10).all()
    assert np.abs(est / true - 1).max() < 0.15, (est, true)


@pytest.mark.parametrize("group, n", [("none", 0), ("kinematics", 48), ("contact", 64), ("both", 88)])
def test_groups_have_the_sizes_of_table_3_2(group, n):
    assert len(QUADRUPED.augmentation_groups[group]) == n


def test_torch_rendering_equals_numpy():
    import torch

    from plants.augment import torch_function

    rng = np.random.default_rng(5)
    state = np.zeros((200, N_IN))
    state[:, Q0:Q0 + 12] = rng.uniform(-2.5, 2.5, (200, 12))
    state[:, QP0:QP0 + 12] = rng.uniform(-2.5, 2.5, (200, 12))
    state[:, TAU0:TAU0 + 12] = rng.uniform(-18, 18, (200, 12))
    want = UNSCALED(state) * 1.0
    got = torch_function(AUG_SYMBOLS, BOTH)(torch.tensor(state)).numpy()
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
