"""Observation normalisation (``obs_normalization``): the running statistics are kept during
rollouts, saved with the run (actor.pt and model.zip), applied in front of the actor in the
evaluations and by every reader of the actor file, and restored on resume."""
import numpy as np
import pytest
import torch

from common.actor_file import load_actor
from common.obs_normalizer import Normalize, ObsNormalizer
from training.checkpoint import checkpoint_state
from training.run import RunError, Trainer
from tests.training.test_run import tiny


def test_a_normalised_run_saves_its_statistics_in_the_actor_and_the_checkpoint(tmp_path):
    trainer = Trainer(tiny(tmp_path, max_env_steps=2 * 128, obs_normalization=True))
    trainer.run()
    d = tmp_path / "tiny"
    mlp, meta = load_actor(d / "actor.pt")
    assert isinstance(mlp[0], Normalize)
    norm = ObsNormalizer.from_dict(meta["obs_normalizer"], meta["sizes"][0], "actor.pt")
    live = trainer.normalizer.obs_rms
    assert np.array_equal(norm.mean, live.mean) and np.array_equal(norm.var, live.var)
    assert norm.count > 2 * 128  # every rollout step (and the resets) updated it
    assert (norm.var > 0).any() and not np.allclose(norm.mean, 0)
    saved = checkpoint_state(d)["obs_normalizer"]
    assert np.array_equal(np.array(saved["mean"]), norm.mean)
    # the frozen actor computes MLP((x - mean) / sqrt(var + eps)), clipped
    x = torch.randn(32, meta["sizes"][0]) * 3
    want = np.clip((x.numpy() - norm.mean) / np.sqrt(norm.var + norm.epsilon), -norm.clip,
                   norm.clip).astype(np.float32)
    inner = torch.nn.Sequential(*list(mlp)[1:])
    with torch.no_grad():
        assert torch.allclose(mlp(x), inner(torch.from_numpy(want)), atol=1e-5)


def test_without_the_switch_the_actor_file_holds_no_normaliser(tmp_path):
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    mlp, meta = load_actor(tmp_path / "tiny" / "actor.pt")
    assert "obs_normalizer" not in meta and not isinstance(mlp[0], Normalize)


@pytest.mark.slow
def test_resume_restores_the_statistics(tmp_path):
    """A resumed run continues from the saved statistics (not fresh ones): its count goes on
    from the checkpoint's."""
    Trainer(tiny(tmp_path, max_env_steps=2 * 128, obs_normalization=True)).run()
    before = checkpoint_state(tmp_path / "tiny")["obs_normalizer"]
    trainer = Trainer(tiny(tmp_path, max_env_steps=3 * 128, obs_normalization=True, resume=True))
    trainer.run()
    after = trainer.normalizer.obs_rms
    # one more rollout of 16 x 8 plus the reset's 16 observations
    assert after.count == pytest.approx(before["count"] + 128 + 16)


def test_resume_refuses_a_checkpoint_without_statistics_and_a_changed_switch(tmp_path):
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    with pytest.raises(RunError, match="obs_normalization"):
        Trainer(tiny(tmp_path, max_env_steps=256, obs_normalization=True, resume=True)).run()


def test_the_evaluations_run_the_actor_behind_its_frozen_normaliser(tmp_path):
    """The run's final evaluation equals evaluating the saved actor file (normaliser first) on
    the same episodes: training's evaluations see what export and SIL see."""
    from training.evaluate import evaluate_policy, mlp_policy
    from training.run import FINAL

    trainer = Trainer(tiny(tmp_path, max_env_steps=2 * 128, obs_normalization=True))
    res = trainer.run()
    mlp, _ = load_actor(tmp_path / "tiny" / "actor.pt")
    again = evaluate_policy(mlp_policy(mlp), trainer.system, "both", episodes=16,
                            seed=trainer.eval_seed(2, FINAL), episode_steps=trainer.episode_steps,
                            nthread=1)
    assert again.mean_return == pytest.approx(res.final_eval.mean_return, rel=1e-9)
    assert again.rates == res.final_eval.rates
