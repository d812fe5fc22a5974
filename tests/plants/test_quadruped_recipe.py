"""The recipe levers of issue 23 in the plant, given to every arm alike: the sketch amplitude
scaled by the command, the once-per-flight apex reward, ``jump_apex`` false at spawn (robots
start at rest in the air), 10 s episodes, actions clipped at +-1 rad after the 0.25 scale."""
import numpy as np
import pytest

from plants.batch_env import make_task
from plants.systems.quadruped import (ACTION_BOUND, ACTION_SCALE, Q_DEFAULT, QUADRUPED,
                                      SKETCH_AMPLITUDE, S_APEX, W_APEX, nominal_pose, sketch_gain)
from training.presets import PRESETS


def test_the_sketch_amplitude_follows_the_measured_open_loop_mapping():
    z = np.array([0.3, 0.39, 0.55, 0.635, 0.72, 0.92, 1.2])
    np.testing.assert_allclose(sketch_gain(z), [0.5, 0.5, 1.0, 1.25, 1.5, 2.0, 2.0])
    phase, ground = np.full(2, np.pi / 2), np.array([True, True])
    q = nominal_pose(phase, ground, np.array([0.55, 0.92]))
    np.testing.assert_allclose(q[0], Q_DEFAULT + SKETCH_AMPLITUDE)
    np.testing.assert_allclose(q[1], Q_DEFAULT + 2 * SKETCH_AMPLITUDE)
    np.testing.assert_allclose(nominal_pose(phase, ~ground, np.array([0.55, 0.92])),
                               np.tile(Q_DEFAULT, (2, 1)))


def test_the_controller_scales_the_sketch_by_each_robots_command():
    t = make_task(QUADRUPED, 2, "none", seed=0, nthread=1, noise=False)
    t.reset(initial_state=np.stack([np.concatenate([[z, 0.31], Q_DEFAULT]) for z in (0.55, 0.9)]))
    for _ in range(10):
        t.observe()
        if t.controller.on_ground.all():
            break
        t.step(np.zeros((2, 12)))
    c = t.controller
    assert c.on_ground.all() and (c.phase > 0).all()
    offset = (c.q_nom - Q_DEFAULT)[:, 1] / (np.sin(c.phase) * SKETCH_AMPLITUDE[1])  # the hip
    np.testing.assert_allclose(offset, sketch_gain(np.array([0.55, 0.9])))


def test_no_jump_apex_at_spawn():
    """Released at rest in the air, a robot's first steps are at |V_z| < 0.1 m/s in flight: no
    apex (and no apex reward) until it has touched down."""
    t = make_task(QUADRUPED, 8, "none", seed=1, nthread=1, noise=False)
    t.reset()
    t.observe()
    t.step(np.zeros((8, 12)))
    assert not t.final_success(t.state(), np.arange(8))["jump_apex"].any()
    assert (t.last_terms["apex"] == 0).all()


def test_the_apex_reward_is_paid_once_per_flight_at_its_first_apex():
    """After a touchdown, the first step in flight at |V_z| < 0.1 m/s earns
    W_APEX exp(-((z - z_cmd) / S_APEX)^2); the next steps of the same apex earn nothing; a new
    touchdown makes the next apex pay again."""
    t = make_task(QUADRUPED, 2, "none", seed=0, nthread=1, noise=False)
    air = np.concatenate([[0.8, 0.75], Q_DEFAULT])
    t.reset(initial_state=np.tile(air, (2, 1)))
    t._push_every = 10**9
    t._qvel[:, 2] = 0.049  # rising slowly: at the apex over the next step
    t._apex_due[:] = True  # as if both had just left the ground
    t._landed[:] = True
    t.observe()
    t.step(np.zeros((2, 12)))
    z = t._qpos[:, 2]
    np.testing.assert_allclose(t.last_terms["apex"], W_APEX * np.exp(-((z - 0.8) / S_APEX) ** 2))
    assert (t.last_terms["apex"] > 0.3 * W_APEX).all()  # 5 cm low: exp(-1)
    t.observe()
    t.step(np.zeros((2, 12)))
    assert (t.last_terms["apex"] == 0).all()  # same flight: paid already
    t._apex_due[0] = True  # a touchdown in between
    t._qvel[:, 2] = 0.049
    t.observe()
    t.step(np.zeros((2, 12)))
    assert t.last_terms["apex"][0] > 0 and t.last_terms["apex"][1] == 0


def test_episodes_are_ten_seconds_and_actions_reach_one_radian():
    assert QUADRUPED.default_episode_seconds == 10.0
    for arm in ("quadruped-aug", "quadruped-naive"):
        assert PRESETS[arm]["episode_seconds"] == 10.0 and PRESETS[arm]["obs_normalization"]
    assert ACTION_BOUND * ACTION_SCALE == pytest.approx(1.0) and QUADRUPED.action_bound == 4.0
    aug, naive = PRESETS["quadruped-aug"], PRESETS["quadruped-naive"]
    assert {k for k in aug if aug[k] != naive.get(k)} == {"augmentation_group"}


def test_evaluations_record_the_apex_slope():
    from plants.systems.quadruped import apex_slope
    from training.checkpoint import metric_fields
    from training.evaluate import evaluate_policy

    z_cmd = np.array([0.5, 0.6, 0.7, 0.8, 0.9])
    assert apex_slope(0.1 + 0.9 * z_cmd, z_cmd) == pytest.approx(0.9)
    assert apex_slope(np.full(5, 0.6), z_cmd) == pytest.approx(0.0, abs=1e-12)
    assert np.isnan(apex_slope(np.array([0.6, np.nan, np.nan, 0.7, np.nan]), z_cmd))
    assert "eval_apex_slope" in metric_fields(QUADRUPED.success_metrics, QUADRUPED.error_metrics,
                                              QUADRUPED.summary_metrics)
    res = evaluate_policy(lambda obs: np.zeros((len(obs), 12), np.float32), QUADRUPED, "none",
                          episodes=16, seed=1, episode_steps=120, nthread=1)
    assert set(res.summary) == {"apex_slope"} and "apex_slope" in res.table()
    # the command-scaled sketch alone: the first hops follow the command
    assert res.summary["apex_slope"] > 0.5


def test_each_jump_is_counted_once_at_its_first_apex_and_averaged_per_episode():
    """The typical jump (reports' per-jump error and slope): each flight's first apex after a
    touchdown counts once, before any termination; an episode's mean apex lies at or below its
    highest apex, and its mean |apex - z_cmd| is at least |mean apex - z_cmd|."""
    t = make_task(QUADRUPED, 2, "none", seed=0, nthread=1, noise=False)
    air = np.concatenate([[0.8, 0.75], Q_DEFAULT])
    t.reset(initial_state=np.tile(air, (2, 1)))
    t._push_every = 10**9
    t._qvel[:, 2] = 0.049
    t._apex_due[:], t._landed[:] = True, True
    t._ended[1] = True  # terminated before this step: its jump does not count
    t.observe()
    t.step(np.zeros((2, 12)))
    t.observe()
    t.step(np.zeros((2, 12)))  # the same flight: no second jump
    ep = t.final_episodes(np.arange(2))
    z = ep["jump_z"][0]
    assert ep["jumps"].tolist() == [1, 0] and np.isnan(ep["jump_z"][1])
    assert 0.7 < z <= ep["apex_z"][0] and ep["jump_error"][0] == pytest.approx(abs(z - 0.8))
    t.reset(np.array([0]))
    assert t.final_episodes(np.array([0]))["jumps"][0] == 0
    # the sketch alone, many flights: every episode's mean jump is at most its highest apex
    per = {}
    from training.evaluate import evaluate_policy

    evaluate_policy(lambda obs: np.zeros((len(obs), 12), np.float32), QUADRUPED, "none",
                    episodes=8, seed=3, episode_steps=300, nthread=1, per_episode=per)
    some = per["jumps"] > 0
    assert some.any() and (per["jumps"][some] >= 1).all()
    assert (per["jump_z"][some] <= per["apex_z"][some] + 1e-12).all()
    assert (per["jump_error"][some] >= np.abs(per["jump_z"][some] - per["z_cmd"][some]) - 1e-12).all()


def test_the_hop_to_hop_scatter_is_the_std_of_an_episodes_jumps():
    """final_episodes' jump_std: the population std of each flight's first apex (NaN below 2)."""
    t = make_task(QUADRUPED, 3, "none", seed=0, nthread=1)
    t.reset()
    t._jumps[:] = 0.0
    for i, zs in enumerate(([0.70, 0.74, 0.78], [0.6], [])):
        for z in zs:
            t._jumps[i] += [1.0, z, abs(z - t.z_cmd[i]), z * z]
    ep = t.final_episodes(np.arange(3))
    assert ep["jump_std"][0] == pytest.approx(np.std([0.70, 0.74, 0.78]), abs=1e-9)
    assert np.isnan(ep["jump_std"][1]) and np.isnan(ep["jump_std"][2])
