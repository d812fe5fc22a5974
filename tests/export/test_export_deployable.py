"""The deployable torch module: SB3 deterministic actions, the float32 wrap, safe errors."""
from __future__ import annotations

import numpy as np
import torch

from export.deployable import ERR_INPUT_NONFINITE, ERR_OUTPUT_NONFINITE, OK, wrap_angle_f32
from plants.observation import Observer
from plants.systems import get_system


def test_matches_sb3_predict_deterministic(run_dir, deployable):
    """DeployablePolicy's action equals PPO.predict(obs, deterministic=True) on the Observer's
    noise-free observation of the same float32 state, within 2e-6 (float64 vs float32 wrap)."""
    from stable_baselines3 import PPO

    model = PPO.load(run_dir / "model.zip", device="cpu")
    system = get_system("cartpole")
    rng = np.random.default_rng(0)
    state = rng.uniform([-3, -9, -5, -20], [3, 9, 5, 20], (2000, 4)).astype(np.float32)
    prev = rng.uniform(-1, 1, (2000, 1)).astype(np.float32)
    obs = Observer(system, "both")(state.astype(np.float64), prev.astype(np.float64))
    want, _ = model.predict(obs, deterministic=True)
    action, command, status = deployable.rollout_step(state, prev)
    assert (status == OK).all()
    assert np.abs(action - want).max() <= 2e-6, np.abs(action - want).max()
    assert np.allclose(command, action * 4.0)
    assert 0.05 < (np.abs(action) == 1.0).mean() < 0.95  # the fixture reaches the clip limits


def test_wrap_matches_float64_and_range():
    """The float32 wrap lies in [-pi, pi] and is within 1e-5 rad of the float64 wrap of
    plants.system for |a| <= 100 rad: 2 pi rounded to float is 1.7e-7 rad long, so 16 turns
    accumulate 2.8e-6, plus the rounding of a + pi."""
    from plants.system import wrap_angle

    a = np.linspace(-100, 100, 100001).astype(np.float32)
    w = wrap_angle_f32(torch.from_numpy(a)).numpy()
    ref = wrap_angle(a.astype(np.float64))
    assert np.all(w >= -np.float32(np.pi)) and np.all(w <= np.float32(np.pi))
    d = np.abs(w - ref)
    d = np.minimum(d, 2 * np.pi - d)  # -pi and pi are the same angle
    assert d.max() < 1e-5


def test_nonfinite_and_overflow_give_zero(deployable):
    """NaN/Inf inputs give status ERR_INPUT_NONFINITE and action 0; a finite input that
    overflows the network (theta_dot^3 = inf) gives ERR_OUTPUT_NONFINITE and action 0; never
    NaN out."""
    state = np.array([[np.nan, 0, 0, 0], [0, np.inf, 0, 0], [0, 0, 0, 1e13], [0, 0, 0, 0]],
                     np.float32)
    prev = np.array([[0], [0], [0], [np.nan]], np.float32)
    action, command, status = deployable.rollout_step(state, prev)
    assert list(status) == [ERR_INPUT_NONFINITE, ERR_INPUT_NONFINITE, ERR_OUTPUT_NONFINITE,
                            ERR_INPUT_NONFINITE]
    assert np.all(action == 0) and np.all(command == 0)
