"""The batched environment honours stable-baselines3's VecEnv contract and the gymnasium API."""
import gymnasium as gym
import numpy as np
from stable_baselines3.common.env_checker import check_env

import sim  # noqa: F401  (registers the gymnasium id)
from plants.batch_env import BatchedTask
from plants.systems import get_system
from plants.vec_env import BatchedVecEnv

CARTPOLE = get_system("cartpole")


def make(n=8, steps=5, seed=0):
    return BatchedVecEnv(BatchedTask(CARTPOLE, n, "both", episode_steps=steps, seed=seed, nthread=1))


def test_timeouts_are_truncations_with_terminal_observation_and_auto_reset():
    """After episode_steps steps every env is done, flagged TimeLimit.truncated, carries the
    observation of its final state, and the returned observation is of a fresh episode."""
    env = make(steps=3)
    env.reset()
    for _ in range(2):
        _, _, done, infos = env.step(np.zeros((8, 1)))
        assert not done.any()
    obs, _, done, infos = env.step(np.zeros((8, 1)))
    assert done.all()
    for i, info in enumerate(infos):
        assert info["TimeLimit.truncated"] is True
        assert info["terminal_observation"].shape == (10,)
        assert info["episode"]["l"] == 3
        assert not np.allclose(info["terminal_observation"], obs[i])
    assert (env.task.t == 0).all() and (env.task.prev_action == 0).all()
    stats = env.task.pop_stats()
    assert stats.episodes == 8 and stats.terminated == 0


def test_leaving_the_rail_terminates_without_truncation():
    """A cart placed beyond |x| = 3 m ends its episode as terminated, not truncated."""
    env = make(n=2, steps=100)
    env.reset()
    env.task.set_state(np.array([[3.5, 0, 0, 0], [0, 0, 0, 0]]))
    _, _, done, infos = env.step(np.zeros((2, 1)))
    assert done.tolist() == [True, False]
    assert infos[0]["TimeLimit.truncated"] is False
    assert env.task.pop_stats().terminated == 1


def test_actions_are_clipped_and_scaled_to_four_newtons():
    """An action of 7 applies +4 N; the observation's previous action is the clipped 1.0."""
    env = make(n=1)
    env.reset()
    obs, *_ = env.step(np.array([[7.0]]))
    assert env.task._ctrl[0, 0] == 4.0
    assert abs(obs[0, 4] - 1.0) < 1e-6


def test_initial_states_lie_in_spec_ranges_and_seeding_reproduces():
    """Table 2.7 ranges; the same seed gives the same initial states."""
    a, b = make(n=256, seed=3), make(n=256, seed=3)
    a.seed(11), b.seed(11)
    a.reset(), b.reset()
    s = a.task.state()
    assert (s >= CARTPOLE.init_low).all() and (s <= CARTPOLE.init_high).all()
    np.testing.assert_array_equal(s, b.task.state())


def test_single_env_passes_gymnasium_checker():
    """The registered gymnasium id works with SB3's env checker."""
    env = gym.make("tinypolicy/CartpoleSwingup-v0", episode_seconds=0.5)
    check_env(env.unwrapped, warn=True)
    obs, info = env.reset(seed=1)
    assert obs.shape == (10,)


def test_gymnasium_ids_for_any_system():
    """One generic id takes any system, a plant from outside the project included; each built-in
    system has its own id too."""
    from plants import builtin_ids

    env = gym.make("tinypolicy/System-v0", system="tests.plants.pendulum", episode_seconds=0.2)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    assert env.unwrapped.task.system.name == "tests.plants.pendulum"
    for env_id, name in builtin_ids().items():
        assert gym.spec(env_id).kwargs["system"] == name
    assert gym.spec("tinypolicy/Quadruped-v0").kwargs["system"] == "quadruped"
