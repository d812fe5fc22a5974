"""SB3 zips from the real library (PPO, A2C, SAC, TD3), with and without VecNormalize: the
generated C against ``model.predict(obs, deterministic=True)`` (normalised by the
VecNormalize the model was trained with), action bounds included, to 1e-5."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from export.network import ExportError
from export.sources import load_sb3_zip

TOL = 1e-5
ALGOS = {"ppo": (PPO, dict(n_steps=32, batch_size=32)), "a2c": (A2C, dict(n_steps=8)),
         "sac": (SAC, dict(learning_starts=8, batch_size=8)),
         "td3": (TD3, dict(learning_starts=8, batch_size=8))}


def _env():
    # Pendulum: 3 observations, one action in [-2, 2] (bounds other than [-1, 1] on purpose)
    return DummyVecEnv([lambda: gym.make("Pendulum-v1")])


def _train(tmp_path, algo: str, vec_normalize: bool, seed: int = 0):
    """A briefly trained model (learn() ran, so the zip records how it was trained) with its
    actor weights redrawn larger (seeded): the actions must reach the bounds and the tanh
    saturation, which an untrained actor's small outputs never do."""
    cls, kw = ALGOS[algo]
    env = VecNormalize(_env(), norm_reward=True) if vec_normalize else _env()
    model = cls("MlpPolicy", env, seed=seed, policy_kwargs=dict(net_arch=[16, 16]), **kw)
    model.learn(32)
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        actor = model.policy.actor if algo in ("sac", "td3") else model.policy
        for name, p in actor.named_parameters():
            if "critic" not in name and "value_net" not in name and "log_std" not in name:
                p.copy_(torch.randn(p.shape, generator=gen) * 0.8)
    if vec_normalize:  # statistics far from (0, 1), so that forgetting them shows
        rng = np.random.default_rng(seed)
        env.obs_rms.mean = rng.uniform(-1, 1, 3)
        env.obs_rms.var = rng.uniform(0.05, 4, 3)
        env.clip_obs = 2.5  # some inputs clip
        env.save(str(tmp_path / f"{algo}_vecnormalize.pkl"))
    model.save(str(tmp_path / f"{algo}.zip"))
    return model, env


def _observations(n=3000, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform([-1.5, -1.5, -10], [1.5, 1.5, 10], (n, 3)).astype(np.float32)


@pytest.mark.parametrize("algo", sorted(ALGOS))
@pytest.mark.parametrize("normalized", [False, True], ids=["raw", "vecnormalize"])
def test_c_matches_predict(tmp_path, build_c, algo, normalized):
    """policy_infer(obs) == predict(normalize_obs(obs), deterministic=True) within 1e-5, the
    clip (PPO/A2C) or the tanh rescale to [-2, 2] (SAC/TD3) included, and some actions on the
    bounds; the embedded self-test passes."""
    model, env = _train(tmp_path, algo, normalized)
    obs = _observations()
    want, _ = model.predict(env.normalize_obs(obs) if normalized else obs, deterministic=True)
    vn = tmp_path / f"{algo}_vecnormalize.pkl" if normalized else None
    source = load_sb3_zip(tmp_path / f"{algo}.zip", vec_normalize=vn)
    assert (source.network.input_stage is not None) == normalized
    c = build_c(source)
    rc, got = c.infer(obs)
    assert (rc == 0).all()
    assert np.abs(got - want).max() <= TOL, np.abs(got - want).max()
    assert np.abs(got).max() <= 2.0 and (np.abs(want) > 1.99).mean() > 0.05
    assert c.self_test() < TOL
    if algo in ("ppo", "sac"):  # the Eigen variant emits the same stages
        from export import eigen

        exe = eigen.build_driver(tmp_path / "policy", tmp_path / "eigen")
        worst, y, rc_e = eigen.run_driver(exe, obs)
        assert worst < TOL and (rc_e == 0).all() and np.abs(y - want).max() <= TOL


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_vecnormalize_without_statistics_is_refused(tmp_path, algo):
    """An on-policy zip trained under VecNormalize, exported without its statistics, is
    refused; the same algorithm trained without it is not. (Off-policy zips do not record it:
    the README warns.)"""
    _train(tmp_path, algo, vec_normalize=True)
    with pytest.raises(ExportError, match="trained with VecNormalize.*--vec-normalize"):
        load_sb3_zip(tmp_path / f"{algo}.zip")
    plain = tmp_path / "plain"
    plain.mkdir()
    _train(plain, algo, vec_normalize=False)
    assert load_sb3_zip(plain / f"{algo}.zip").network.input_stage is None


def _vn_file(tmp_path):
    VecNormalize(_env()).save(str(tmp_path / "vn.pkl"))
    return tmp_path / "vn.pkl"


def test_bad_vecnormalize_file_one_line(tmp_path):
    """Not a VecNormalize pickle, the statistics given as the model, or a pickle that would run
    foreign code: one line each, no code run."""
    import pickle

    _train(tmp_path, "ppo", vec_normalize=False)
    (tmp_path / "junk.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ExportError, match="not a readable VecNormalize"):
        load_sb3_zip(tmp_path / "ppo.zip", vec_normalize=tmp_path / "junk.pkl")
    with pytest.raises(ExportError, match="a pickle, not an SB3 zip.*--vec-normalize"):
        load_sb3_zip(_vn_file(tmp_path))  # the statistics given as the model
    (tmp_path / "evil.pkl").write_bytes(pickle.dumps(print))
    with pytest.raises(ExportError, match="refusing to load builtins.print"):
        load_sb3_zip(tmp_path / "ppo.zip", vec_normalize=tmp_path / "evil.pkl")


def test_full_policy_with_vecnormalize(tmp_path, run_dir):
    """The project's own cartpole zip with VecNormalize statistics, exported with --system:
    policy_act (wrap, scale, augment, normalise, MLP, clip) == SB3's predict on the
    normalised observation of the deployable policy, within 1e-5."""
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    from export.measure.cpolicy import CPolicy
    from export.deployable import DeployablePolicy
    from export.pipeline import export
    from plants.systems import get_system

    venv = VecNormalize(_env())
    n_in = 10  # cartpole, augmentation group "both"
    rng = np.random.default_rng(4)
    venv.obs_rms = RunningMeanStd(shape=(n_in,))
    venv.obs_rms.mean, venv.obs_rms.var = rng.uniform(-0.5, 0.5, n_in), rng.uniform(0.1, 3, n_in)
    venv.save(str(tmp_path / "vn.pkl"))
    source = load_sb3_zip(run_dir / "model.zip", vec_normalize=tmp_path / "vn.pkl")
    c = CPolicy.build(export(source, tmp_path / "e", cost=False, system="cartpole",
                             augmentation_group="both").out_dir)
    model = PPO.load(str(run_dir / "model.zip"), device="cpu")
    pol = DeployablePolicy(get_system("cartpole"), "both", source.network.to_torch())
    state = rng.uniform([-2, -4, -2, -6], [2, 4, 2, 6], (2000, 4)).astype(np.float32)
    prev = rng.uniform(-1, 1, (2000, 1)).astype(np.float32)
    with torch.no_grad():
        obs = pol.observation(torch.from_numpy(state), torch.from_numpy(prev)).numpy()
    want, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    rc, got = c.act(state, prev)
    assert (rc == 0).all() and np.abs(got - np.clip(want, -1, 1)).max() <= TOL
    assert c.self_test() < TOL


def test_cli_vec_normalize(tmp_path, capsys):
    """python -m export --sb3-zip Z --vec-normalize PKL exports (the statistics' sha256 in the
    banner); without it an on-policy VecNormalize zip is one error line, exit 2, no output."""
    from export.__main__ import main

    _train(tmp_path, "ppo", vec_normalize=True)
    args = ["--sb3-zip", str(tmp_path / "ppo.zip"), "--no-cost", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--vec-normalize" in err[0] and not (tmp_path / "bad").exists()
    out = tmp_path / "ok"
    assert main([*args, "--vec-normalize", str(tmp_path / "ppo_vecnormalize.pkl"),
                 "--out", str(out)]) == 0
    assert "Also from: ppo_vecnormalize.pkl\n *   sha256" in (out / "policy.c").read_text()
