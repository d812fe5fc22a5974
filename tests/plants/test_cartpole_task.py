"""Reward, noise, scaling, success and augmentations against values worked out by hand."""
import numpy as np
import pytest
import torch

from plants.augment import numpy_function, render_c, select, torch_function
from plants.observation import Observer
from plants.system import TaskParams
from plants.systems.cartpole import CARTPOLE, reward, success


def test_reward_at_upright_rest_at_origin_is_the_sum_of_the_weights():
    """x = θ = θ̇ = a = 0: every exp term is 1, so r = 3 + 7 + 0.01 + 1e-5 = 10.01001."""
    r = reward(np.zeros((1, 4)), np.zeros((1, 1)), TaskParams())
    assert r[0] == pytest.approx(10.01001, abs=1e-12)


def test_reward_terms_by_hand():
    """x = 1, θ = π/2, θ̇ = 2, a = 1:
    3 e^(−1/3) + 7 e^(−π/4) + 0.01 e^(−4/14) + 1e−5 e^(−1/4)
    = 2.149594 + 3.191567 + 0.007515 + 0.0000078 = 5.348684."""
    r = reward(np.array([[1.0, np.pi / 2, 0.0, 2.0]]), np.array([[1.0]]), TaskParams())
    assert r[0] == pytest.approx(5.348684, abs=2e-6)


def test_reward_wraps_the_angle():
    """θ = 2π is upright again: same reward as θ = 0."""
    r0 = reward(np.zeros((1, 4)), np.zeros((1, 1)), TaskParams())
    r1 = reward(np.array([[0, 2 * np.pi, 0, 0]]), np.zeros((1, 1)), TaskParams())
    assert r1[0] == pytest.approx(r0[0])


def test_coupled_reward_scales_the_cart_term():
    """Coupled, σ = 4π, θ = π: r_x = 3 e^(−π²/4π) = 3 e^(−π/4) = 1.367814; r_θ = 7 e^(−π) = 0.302497;
    r_θ̇ = 0.01, r_a = 1e−5: total 1.680321."""
    r = reward(np.array([[0, np.pi - 1e-12, 0, 0]]), np.zeros((1, 1)), TaskParams(True, 4 * np.pi))
    assert r[0] == pytest.approx(1.680321, abs=2e-6)


def test_success_thresholds():
    """Vertical |θ| < 0.2π = 0.628; slow |θ̇| < 0.3π = 0.942; centred also |x| < 0.3."""
    s = np.array([[0.0, 0.62, 0.0, 0.94],   # stable and centred
                  [0.31, 0.0, 0.0, 0.0],    # stable, not centred
                  [0.0, 0.63, 0.0, 0.0],    # not vertical
                  [0.0, 0.0, 0.0, 0.95],    # not slow
                  [0.0, -0.62 + 2 * np.pi, 0.0, 0.0]])  # wraps: vertical
    m = success(s)
    assert m["pole_stable"].tolist() == [True, True, False, False, True]
    assert m["cart_centered"].tolist() == [True, False, False, False, True]
    assert m["pole_vertical"].tolist() == [True, True, False, True, True]
    assert m["pole_slow"].tolist() == [True, True, True, False, True]


def test_observation_scaling_noise_and_augmentation_order():
    """State [1, 0.5, 2, −3], previous action 0.25, noise at +1 everywhere:
    noisy raw = [1.001, 0.501, 2.01, −2.99, 0.25]; scaled by [0.33, 0.318, 0.224, 0.0652, 1];
    then cos θ, sin θ, 0.0002 θ̇², cos²θ, 0.0045 θ̇³ of the noisy θ = 0.501, θ̇ = −2.99."""
    obs = Observer(CARTPOLE, "both")
    got = obs(np.array([[1.0, 0.5, 2.0, -3.0]]), np.array([[0.25]]), np.ones((1, 5)))[0]
    raw = np.array([1.001, 0.501, 2.01, -2.99, 0.25])
    th, thd = 0.501, -2.99
    want = np.concatenate([raw * [0.33, 0.318, 0.224, 0.0652, 1.0],
                           [np.cos(th), np.sin(th), 0.0002 * thd**2, np.cos(th) ** 2, 0.0045 * thd**3]])
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert obs.dim == 10


def test_observation_wraps_theta_to_minus_pi_pi():
    """θ = 3π/2 is observed as −π/2."""
    got = Observer(CARTPOLE, "none")(np.array([[0, 1.5 * np.pi, 0, 0]]), np.zeros((1, 1)))[0]
    assert got[1] == pytest.approx(-0.5 * np.pi * 0.318, rel=1e-6)


@pytest.mark.parametrize("group,names", [
    ("none", []), ("dynamics", ["cos_theta", "sin_theta", "theta_dot_sq"]),
    ("controls", ["cos_theta", "cos_sq_theta", "theta_dot_cubed"]),
    ("both", ["cos_theta", "sin_theta", "theta_dot_sq", "cos_sq_theta", "theta_dot_cubed"])])
def test_augmentation_groups(group, names):
    """Groups hold SPEC.md's terms in order (eq. 3.1, 3.2, and both together)."""
    assert [a.name for a in select(CARTPOLE.augmentations, CARTPOLE.augmentation_groups, group)] == names


def test_unknown_augmentation_group_is_refused():
    with pytest.raises(ValueError, match="unknown augmentation group 'sines'"):
        select(CARTPOLE.augmentations, CARTPOLE.augmentation_groups, "sines")


def test_numpy_torch_and_c_renderings_agree():
    """The three renderings of the one definition give the same values; the C shares cos θ."""
    augs = select(CARTPOLE.augmentations, CARTPOLE.augmentation_groups, "both")
    states = np.random.default_rng(1).uniform(-4, 4, (100, 4))
    np_vals = numpy_function(CARTPOLE.state_symbols, augs)(states)
    t_vals = torch_function(CARTPOLE.state_symbols, augs)(torch.as_tensor(states)).numpy()
    np.testing.assert_allclose(np_vals, t_vals, rtol=1e-12)
    c = render_c(CARTPOLE.state_symbols, ["x", "th", "xd", "thd"], augs)
    assert c.function_calls == {"cosf": 1, "sinf": 1}
    env = {"cosf": np.cos, "sinf": np.sin}
    for i in range(5):
        scope = dict(env, x=states[i, 0], th=states[i, 1], xd=states[i, 2], thd=states[i, 3])
        for name, expr in c.temporaries:
            scope[name] = eval(expr.replace("F", ""), scope)  # C float literals end in F
        got = [eval(expr.replace("F", ""), scope) for _, expr in c.outputs]
        np.testing.assert_allclose(got, np_vals[i], rtol=1e-9)
