"""The MuJoCo model against SPEC.md's analytic cart-pole equations."""
import mujoco
import numpy as np

from plants.systems.cartpole import CARTPOLE, analytic_accelerations


def test_mujoco_accelerations_match_the_analytic_equations():
    """At 500 random states and forces, MuJoCo's qacc equals the solution of
    (mc+mp)ẍ − mp l cosθ θ̈ + mp l θ̇² sinθ = u and −cosθ ẍ + l θ̈ − g sinθ = 0 (θ = 0 upright)."""
    model = mujoco.MjModel.from_xml_path(str(CARTPOLE.mjcf_path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    states = rng.uniform([-3, -np.pi, -5, -15], [3, np.pi, 5, 15], (500, 4))
    forces = rng.uniform(-4, 4, 500)
    got = np.empty((500, 2))
    for i, (s, u) in enumerate(zip(states, forces)):
        data.qpos[:] = s[:2]
        data.qvel[:] = s[2:]
        data.ctrl[:] = u
        mujoco.mj_forward(model, data)
        got[i] = data.qacc
    want = analytic_accelerations(states, forces)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


def test_pole_falls_away_from_upright_and_cart_push_tilts_it_back():
    """Sign convention: from θ = +0.1 at rest the pole falls further (θ̈ > 0); pushing the
    cart forward (u > 0) makes θ̈ larger, as cos θ·ẍ enters with a plus sign."""
    a_free = analytic_accelerations(np.array([[0, 0.1, 0, 0]]), np.array([0.0]))[0]
    a_push = analytic_accelerations(np.array([[0, 0.1, 0, 0]]), np.array([4.0]))[0]
    assert a_free[1] > 0 and a_push[1] > a_free[1] and a_push[0] > a_free[0]


def test_model_constants_are_spec():
    """120 Hz physics, 2 substeps per 60 Hz control step, ±4 N actuator, 1 kg + 1 kg."""
    model = mujoco.MjModel.from_xml_path(str(CARTPOLE.mjcf_path))
    assert abs(model.opt.timestep - 1 / 120) < 1e-12
    assert CARTPOLE.control_substeps == 2
    assert abs(CARTPOLE.control_dt() - 1 / 60) < 1e-12
    np.testing.assert_allclose(model.actuator_ctrlrange[0], [-4, 4])
    np.testing.assert_allclose(model.body_mass[1:], [1.0, 1.0])
    np.testing.assert_allclose(model.body_ipos[2], [0, 0, 0.5])
