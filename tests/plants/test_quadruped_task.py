"""The jump task against the thesis's tables: observation layout and scales (Table 2.8), the
filter and PD targets (eq. 2.9, 2.10), the nominal-pose state machine (figure 2-3), rewards
(Table 2.10), success bookkeeping (Table 2.11) and randomisation (Table 2.12)."""
import numpy as np
import pytest

from plants.batch_env import make_task
from plants.systems import get_system
from plants.systems.quadruped import (ACTION_BOUND, ACTION_SCALE, CONTROL_DT, LPF_ALPHA, OBS_NAMES, OBS_NOISE,
                                      OBS_SCALES, Q_DEFAULT, SKETCH_PERIOD, JumpTask,
                                      reward_terms)

QUAD = get_system("quadruped")
STAND = np.concatenate([[0.7, 0.31], Q_DEFAULT])  # z_cmd, z, q


def task(n=2, noise=False, seed=0, group="both"):
    t = make_task(QUAD, n, group, seed=seed, nthread=1, noise=noise)
    assert isinstance(t, JumpTask)
    return t


def test_observation_is_eq_2_8_scaled_by_table_2_8_then_the_88_augmentations():
    t = task()
    t.reset(initial_state=np.tile(STAND, (2, 1)))
    obs = t.observe()
    assert obs.shape == (2, 85 + 88) and t.observer.dim == 173 and len(OBS_NAMES) == 85
    i = {n: k for k, n in enumerate(OBS_NAMES)}
    assert obs[0, i["z"]] == pytest.approx(0.31 * 0.33, abs=1e-6)
    assert obs[0, i["z_cmd"]] == pytest.approx(0.7, abs=1e-6)
    assert obs[0, i["g_z"]] == pytest.approx(-1.0, abs=1e-6)
    assert obs[0, i["qnom_FR_kfe"]] == pytest.approx(1.596976 * 0.318, abs=1e-6)
    assert obs[0, i["q_FL_hfe"]] == pytest.approx(-0.785398 * 0.318, abs=1e-6)
    assert (obs[0, i["sin_phase"]], obs[0, i["cos_phase"]]) == (0.0, 1.0)


def test_noise_is_added_before_scaling_within_table_2_8():
    """With noise on, each entry differs from the noise-free one by at most noise x scale; the
    command, nominal pose, actions and phase carry none."""
    quiet, noisy = task(64, noise=False, seed=3), task(64, noise=True, seed=3)
    for t in (quiet, noisy):
        t.reset(initial_state=np.tile(STAND, (64, 1)))
    diff = np.abs(noisy.observe()[:, :85] - quiet.observe()[:, :85])
    bound = OBS_NOISE * OBS_SCALES + 1e-6
    assert (diff <= bound).all()
    assert (diff[:, OBS_NOISE > 0].max(0) > 0.5 * bound[OBS_NOISE > 0]).all()
    assert (diff[:, OBS_NOISE == 0] < 1e-6).all()


def test_actions_are_low_pass_filtered_targets_around_the_nominal_pose():
    """a_ave = 0.85 a + 0.15 a_ave; PD target = q_nom + 0.25 a_ave (eq. 2.9, 2.10); actions are
    clipped to +-ACTION_BOUND (4: +-1 rad after the scale); the observation's action history is
    a_{t-1}, a_{t-2}."""
    t = task(1)
    t.reset(initial_state=np.concatenate([[0.9, 0.8], Q_DEFAULT])[None])  # in the air
    c = t.controller
    t.observe()
    assert ACTION_BOUND == 4.0 and QUAD.action_bound == ACTION_BOUND
    a = np.linspace(-1.5, 1.5, 12)[None] * ACTION_BOUND
    t.step(a)
    ac = np.clip(a, -ACTION_BOUND, ACTION_BOUND)
    np.testing.assert_allclose(t._ctrl, Q_DEFAULT + ACTION_SCALE * LPF_ALPHA * ac)
    obs = t.observe()
    q_nom = c.q_nom.copy()
    t.step(np.zeros((1, 12)))
    np.testing.assert_allclose(c.a_ave, (1 - LPF_ALPHA) * LPF_ALPHA * ac)
    np.testing.assert_allclose(t._ctrl, q_nom + ACTION_SCALE * c.a_ave)
    np.testing.assert_allclose(c.a1, 0.0)
    np.testing.assert_allclose(c.a2, ac)
    i = OBS_NAMES.index("a1_FR_haa")
    np.testing.assert_allclose(obs[0, i:i + 12], 0.25 * ac[0], atol=1e-6)


def test_state_machine_advances_the_phase_on_the_ground_and_resets_it_in_the_air():
    """Each tick the controller reads the feet's contacts first. Standing: phi grows by
    2 pi dt / T per tick and q_nom follows the sketch; dropped from 0.8 m: phi stays 0 and q_nom
    is the default pose until a foot lands. (Commanded 0.55 m: the sketch at its unscaled
    amplitude, which keeps the feet down over these ticks.)"""
    t = task(2)
    stand = np.concatenate([[0.55, 0.31], Q_DEFAULT])
    t.reset(initial_state=np.stack([stand, np.concatenate([[0.9, 0.8], Q_DEFAULT])]))
    c = t.controller
    for _ in range(10):  # the standing robot starts 8 mm above the floor
        t.observe()
        if c.on_ground[0]:
            break
        t.step(np.zeros((2, 12)))
    assert c.on_ground.tolist() == [True, False]
    step = 2 * np.pi * CONTROL_DT / SKETCH_PERIOD
    assert c.phase[0] == pytest.approx(step) and c.phase[1] == 0.0
    assert not np.allclose(c.q_nom[0], Q_DEFAULT)
    np.testing.assert_allclose(c.q_nom[1], Q_DEFAULT)
    for _ in range(3):
        t.step(np.zeros((2, 12)))
        obs = t.observe()
    assert c.on_ground.tolist() == [True, False]
    assert c.phase[0] == pytest.approx(4 * step) and c.phase[1] == 0.0
    i = OBS_NAMES.index("sin_phase")
    assert obs[0, i] == pytest.approx(np.sin(4 * step), abs=1e-6) and obs[1, i] == 0.0


def test_a_base_on_the_ground_terminates_but_feet_and_shanks_do_not():
    """Upside down at 4 cm the base touches the floor: terminated. Standing: not."""
    t = task(2)
    t.reset(initial_state=np.tile(STAND, (2, 1)))
    t._qpos[1, 2], t._qpos[1, 3:7] = 0.04, [0.0, 1.0, 0.0, 0.0]
    t.observe()
    _, terminated, truncated, _ = t.step(np.zeros((2, 12)))
    assert terminated.tolist() == [False, True] and not truncated.any()
    assert t.last_terms["term"].tolist() == [0.0, -1.0]


def test_randomisation_lies_in_table_2_12():
    t = task(500, seed=1)
    t.reset()
    assert ((t.z_cmd >= 0.5) & (t.z_cmd <= 0.9)).all()
    z = t._qpos[:, 2]
    assert ((z >= 0.39) & (z <= t.z_cmd - 0.05 + 1e-12)).all()
    assert (np.abs(t._qvel[:, 2]) <= 0.05).all() and (t._qvel[:, [0, 1, 3, 4, 5]] == 0).all()
    mu = t._friction[:, t._floor, 0]
    assert ((mu >= 0.75) & (mu <= 1.05)).all() and mu.std() > 0.05
    dq = t._qpos[:, 7:] - Q_DEFAULT
    assert (np.abs(dq[:, 0::3]) <= 0.05 + 1e-12).all()
    assert (dq[:, 1::3] >= -0.85 - 1e-12).all() and (dq[:, 1::3] <= 0.65 + 1e-12).all()
    assert (t._qpos[:, 9::3] <= 2.7 + 1e-12).all()  # knees clipped to their range


def test_pushes_come_every_two_seconds():
    t = task(1)
    t.reset(initial_state=STAND[None])
    t.observe()
    for _ in range(199):
        t.step(np.zeros((1, 12)))
        t.observe()
    v = t._qvel[0, :2].copy()
    t.step(np.zeros((1, 12)))  # t = 199 -> no push; the push lands at the start of t = 200
    t.observe()
    t.step(np.zeros((1, 12)))
    assert np.abs(t._qvel[0, :2] - v).max() > 1e-3


def test_reward_terms_by_hand():
    """At rest, upright, on target, in the nominal pose, with all four feet down and constant
    actions: every exp is 1: 5*2 + 5*3 + 10*3 + 0.5*4 + 10 + 2*12 = 91, less 5e-7 sum(tau^2)."""
    n = 1
    z3, z12 = np.zeros((n, 3)), np.zeros((n, 12))
    tau = np.full((n, 12), 2.0)
    terms = reward_terms(z3, z3, z3, tau, np.zeros((n, 4)), np.ones((n, 4), bool), z12, z12, z12,
                         np.array([0.6]), np.array([0.6]), z12, z12, np.zeros(n, bool))
    assert sum(terms.values())[0] == pytest.approx(91 - 5e-7 * 12 * 4)
    a = np.full((n, 12), 0.01)
    terms = reward_terms(z3, z3, z3, tau, np.zeros((n, 4)), np.ones((n, 4), bool), a, z12, z12,
                         np.array([0.6]), np.array([0.6]), z12, z12, np.zeros(n, bool))
    assert terms["rate"][0] == pytest.approx(-0.001 * 12 * 1.0)  # (0.01 / 0.01)^2
    assert terms["rate2"][0] == pytest.approx(-0.001 * 12 * 1.0)  # 0.01^2 / 0.01^2


def test_success_is_episode_long_and_terminated_episodes_fail():
    """Table 2.11: the jump flags hold if they held at any step; the attitude and velocity
    metrics average the last 100 steps; an episode that ends terminated counts as no success."""
    t = task(3)
    t.reset(initial_state=np.tile(STAND, (3, 1)))
    t.t[:] = 300
    t._hit[:] = [[True, True, True], [True, False, False], [True, True, True]]
    t._window[:, 0, :] = [[0.1], [0.3], [0.1]]  # |g_xy|^2 against 0.2
    t._window[:, 1, :] = [[0.2], [0.2], [0.2]]  # |V_xy|^2 against 0.25
    t._window[:, 2, :] = [[0.1], [1.0], [0.1]]  # |Omega|^2 against 0.25 pi
    got = t.final_success(t.state(), np.arange(3))
    assert got["accurate_jump"].tolist() == [True, False, True]
    assert got["upright"].tolist() == [True, False, True]
    assert got["lin_vel"].tolist() == [True, True, True]
    assert got["ang_vel"].tolist() == [True, False, True]
    t._book(t.state(), np.array([False, False, True]), np.array([True, True, False]))
    s = t.pop_stats()
    assert (s.episodes, s.terminated) == (3, 1)
    assert s.successes["accurate_jump"] == 1 and s.successes["height_reached"] == 2


def test_the_vec_env_and_gymnasium_wrappers_run_the_jump():
    """SB3's VecEnv contract (time-outs truncate, terminal observation, auto-reset of the
    controller) and the single-env gymnasium API, on the jump."""
    from plants.gym_env import SystemEnv
    from plants.vec_env import BatchedVecEnv

    env = BatchedVecEnv(make_task(QUAD, 3, "both", episode_steps=3, seed=0, nthread=1))
    env.reset()
    for _ in range(3):
        obs, _, done, infos = env.step(np.full((3, 12), 0.5))
    assert obs.shape == (3, 173)
    for info in infos:
        assert info["terminal_observation"].shape == (173,)
    assert (env.task.t == 0).all() and (env.task.controller.a1 == 0).all()
    single = SystemEnv("quadruped", "both", episode_seconds=0.03)
    single.reset(seed=1)
    for _ in range(3):
        o, r, term, trunc, info = single.step(np.zeros(12))
    assert o.shape == (173,) and (term or trunc)
    assert term or set(info["success"]) == set(QUAD.success_metrics)


def test_apex_error_is_the_highest_apex_before_termination_and_nan_without_one():
    """A robot in the air at rest after a touchdown is at an apex (in flight, |V_z| < 0.1 m/s):
    its error is |z - z_cmd| there; the release at the start is no jump; a standing robot never
    has an apex; an apex after the episode terminated does not count (an evaluation steps
    terminated robots on)."""
    t = task(4)
    air = np.concatenate([[0.9, 0.8], Q_DEFAULT])
    t.reset(initial_state=np.stack([air, STAND, air, air]))
    t._landed[[0, 2]] = True  # as if they had touched down and jumped
    t._ended[2] = True  # as if terminated before this step
    t.observe()
    t.step(np.zeros((4, 12)))
    err = t.final_errors(np.arange(4))["apex_error"]
    assert err[0] == pytest.approx(0.1, abs=0.01)
    assert np.isnan(err[1:]).all()
    t.reset(np.array([0]))
    assert np.isnan(t.final_errors(np.array([0]))["apex_error"][0])


def test_evaluation_and_metrics_csv_carry_the_apex_error():
    from training.checkpoint import metric_fields
    from training.evaluate import evaluate_policy

    assert "eval_apex_error" in metric_fields(QUAD.success_metrics, QUAD.error_metrics)
    res = evaluate_policy(lambda obs: np.zeros((len(obs), 12), np.float32), QUAD, "both",
                          episodes=4, seed=1, episode_steps=20, nthread=1)
    assert set(res.errors) == {"apex_error"}
    assert "apex_error (mean)" in res.table()
