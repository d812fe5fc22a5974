"""The model-based reference controller (plants.reference_controller): LQR design, the energy
identity its swing-up rests on, swing-up and hold, success rate and force limit."""
from __future__ import annotations

import numpy as np
import pytest

from plants.reference_controller import (TOTAL_MASS, EnergyLqrController, com_frame_energy,
                                      evaluate_controller, linearised_upright)
from plants.systems import cartpole as cp

DT = cp.CARTPOLE.control_dt()
SUCCESS_FLOOR = 0.90  # measured 99.5% on these 200 episodes and 99.7% on 1000 (seed 12345)


@pytest.fixture(scope="module")
def ctrl() -> EnergyLqrController:
    return EnergyLqrController()


@pytest.fixture(scope="module")
def random_run(ctrl):
    return evaluate_controller(ctrl, episodes=200, seed=2024, trace=True)


def test_lqr_gain_stabilises_discrete_linearisation(ctrl):
    """The closed loop A − B·K of the 60 Hz zero-order-hold linearisation at upright has
    spectral radius < 1, and the open loop is unstable (so the check means something)."""
    a, b = linearised_upright(DT)
    k = ctrl.gain(DT)
    assert max(abs(np.linalg.eigvals(a))) > 1.0
    assert max(abs(np.linalg.eigvals(a - b @ k))) < 1.0


def test_com_frame_energy_rate_is_force_times_theta_dot_cos_theta():
    """dẼ/dt = u·θ̇·cos θ / (M·g) along the exact dynamics, for random states and forces: the
    identity that lets the pump work with the force itself (checked by a central difference)."""
    rng = np.random.default_rng(0)
    n, h = 64, 1e-6
    s = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-np.pi, np.pi, n),
                         rng.uniform(-3, 3, n), rng.uniform(-10, 10, n)])
    u = rng.uniform(-4, 4, n)
    acc = cp.analytic_accelerations(s, u)
    th_p, th_m = s[:, 1] + h * s[:, 3], s[:, 1] - h * s[:, 3]
    thd_p, thd_m = s[:, 3] + h * acc[:, 1], s[:, 3] - h * acc[:, 1]
    rate = (com_frame_energy(th_p, thd_p) - com_frame_energy(th_m, thd_m)) / (2 * h)
    expected = u * s[:, 3] * np.cos(s[:, 1]) / (TOTAL_MASS * cp.GRAVITY)
    np.testing.assert_allclose(rate, expected, atol=1e-6)
    assert com_frame_energy(np.array([np.pi]), np.zeros(1))[0] == pytest.approx(-2.0)
    assert com_frame_energy(np.zeros(1), np.zeros(1))[0] == pytest.approx(0.0)


@pytest.mark.parametrize("noise", [False, True])
def test_swings_up_from_hanging_at_rest_and_holds(ctrl, noise):
    """From hanging at rest at x = 0 (θ = π), with the observation noise off or on (seeded),
    the pole is stable and the cart centred at the 10 s time-out, without a rail termination.
    (With noise off the controller is seeded by θ̇ = 0.01 rad/s: from exact rest nothing pumps.)"""
    init = np.array([[0.0, np.pi, 0.0, 0.0 if noise else 0.01]])
    res = evaluate_controller(ctrl, episodes=1, seed=7, noise=noise, initial_state=init)
    assert res.terminated == 0
    assert res.rates["pole_stable"] == 1.0
    assert res.rates["cart_centered"] == 1.0


def test_holds_from_near_upright(ctrl):
    """From near-upright states (|θ| ≤ 0.15 rad, |x| ≤ 1 m, small velocities) the pole stays
    stable and the cart centred at the 10 s time-out (with noise), without a rail termination."""
    th = np.linspace(-0.15, 0.15, 7)
    x = np.array([-1.0, 0.0, 1.0])
    grid = np.array([[xx, tt, 0.05 * np.sign(tt), -0.1 * np.sign(tt)] for xx in x for tt in th])
    res = evaluate_controller(ctrl, episodes=len(grid), seed=3, initial_state=grid)
    assert res.terminated == 0
    assert res.rates["pole_stable"] == 1.0
    assert res.rates["cart_centered"] == 1.0


def test_success_on_random_episodes_above_floor(random_run):
    """On 200 seeded episodes from SPEC.md's random initial states, with observation noise,
    pole-stable and cart-centred success are at least SUCCESS_FLOOR (well below the measured
    99.5%, so seed noise cannot fail it but a broken controller does)."""
    res, _ = random_run
    assert res.rates["pole_stable"] >= SUCCESS_FLOOR
    assert res.rates["cart_centered"] >= SUCCESS_FLOOR


def test_force_never_exceeds_limit(ctrl, random_run):
    """|u| ≤ 4 N at every step of the 200 random episodes and for extreme states far outside
    them (large x, θ̇, ẋ), both in the pumping and in the LQR branch."""
    _, forces = random_run
    assert np.all(np.abs(forces) <= cp.FORCE_LIMIT)
    assert np.max(np.abs(forces)) == pytest.approx(cp.FORCE_LIMIT)  # it does saturate
    rng = np.random.default_rng(1)
    s = np.column_stack([rng.uniform(-10, 10, 4000), rng.uniform(-4, 4, 4000),
                         rng.uniform(-20, 20, 4000), rng.uniform(-60, 60, 4000)])
    s[:2000, 1] *= 0.05  # many in the LQR's angle range
    s[:2000, 3] *= 0.01
    u = ctrl(s, ctrl.gain(DT))
    assert u.shape == (4000,)
    assert np.all(np.abs(u) <= cp.FORCE_LIMIT)


def test_an_episode_count_beyond_memory_is_one_line(capsys):
    """Issue 20 item 6: checked before the batch is allocated (it was numpy's MemoryError)."""
    from plants.reference_controller import main
    from tests.bad_input import assert_refused

    rc = main(["--episodes", "1000000000"])
    assert_refused(rc, capsys.readouterr().err, "--episodes 1000000000: needs about",
                   "plants.reference_controller", [])
