"""A run trained behind the observation normaliser (``obs_normalization``): the export folds its
frozen statistics into the generated C's input stage (the mechanism VecNormalize and rsl_rl
statistics use), and the C equals the deployable torch policy (actor.pt's normaliser, then the
MLP) on random, rollout and edge states to common/targets.py's PARITY_ATOL. The quadruped's
controlled step gets the same check in test_controlled_step.py (its fixture's preset
normalises)."""
import json

import numpy as np
import pytest
import torch

from common.targets import PARITY_ATOL
from export.bench import parity_inputs
from export.measure.cpolicy import CPolicy
from export.network import ExportError
from export.pipeline import export
from export.sources import load_run
from sim.sil.tiers import load_torch_policy
from training.config import TrainConfig
from training.run import Trainer

TINY = dict(n_envs=16, n_steps=8, n_minibatches=2, eval_every=2, eval_episodes=16,
            screen_episodes=16, checkpoint_every=1, target_success=None, progress=False,
            sim_threads=1, tensorboard=False, episode_seconds=0.5, max_env_steps=2 * 128)


@pytest.fixture(scope="module")
def normalised(tmp_path_factory):
    root = tmp_path_factory.mktemp("normalised")
    run = Trainer(TrainConfig(name="norm", runs_dir=root, obs_normalization=True,
                              obs_norm_clip=3.0, **TINY)).run().run_dir
    return run, export(load_run(run), root / "export", cost=False)


def test_the_statistics_are_the_input_stage_of_the_c(normalised):
    run, result = normalised
    stage = load_run(run).network.input_stage
    assert stage is not None and stage.clip == 3.0
    assert "running observation normalisation" in json.loads(
        (result.out_dir / "export.json").read_text())["input_stage"]
    c = (result.out_dir / "policy.c").read_text()
    assert "in_inv_std" in c and "in_mean" in c


def test_c_equals_torch_on_random_rollout_and_edge_states(normalised):
    run, result = normalised
    policy = load_torch_policy(run)
    c = CPolicy.build(result.out_dir)
    groups = parity_inputs(policy, n_random=3000)
    clipped = 0
    for name in ("random", "rollout", "edge"):
        s, p = groups[name]
        want, _, status = policy.rollout_step(s, p)
        rc, got = c.act(s, p)
        assert np.array_equal(rc, status), name
        assert np.abs(got - want).max() <= PARITY_ATOL, name
        with torch.no_grad():
            x = policy.observation(torch.as_tensor(s), torch.as_tensor(p))
            clipped += int((policy.mlp[0](x).abs() >= 3.0).sum())
    assert clipped > 0  # the clip of the input stage is exercised


def test_the_normaliser_changes_the_actions(normalised):
    """Without the folded statistics the same weights act differently (the stage is not
    inert): the test above would catch an export that dropped it."""
    run, _ = normalised
    policy = load_torch_policy(run)
    s, p = parity_inputs(policy, n_random=500)["random"]
    want, _, _ = policy.rollout_step(s, p)
    policy.mlp = torch.nn.Sequential(*list(policy.mlp)[1:])
    bare, _, _ = policy.rollout_step(s, p)
    assert np.abs(bare - want).max() > 0.05


def test_a_normalised_run_whose_actor_lacks_the_statistics_is_refused(normalised, tmp_path):
    run, _ = normalised
    from common.actor_file import load_actor, save_actor

    mlp, meta = load_actor(run / "actor.pt")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "config.json").write_text((run / "config.json").read_text())
    save_actor(bad / "actor.pt", torch.nn.Sequential(*list(mlp)[1:]), system=meta["system"],
               augmentation_group=meta["augmentation_group"], activation=meta["activation"],
               log_std=meta["log_std"], scale_reading=meta["scale_reading"])
    with pytest.raises(ExportError, match="normalises observations"):
        load_run(bad)


def test_a_system_with_a_wider_action_bound_is_refused_by_the_generic_c(monkeypatch, tmp_path):
    """policy_act's C clips to [-1, 1]; a system whose actions go further (without a C
    controller of its own, which clips them itself) would disagree with torch: refused."""
    import dataclasses

    import export.pipeline as pipeline
    from plants.systems import get_system
    from training.untrained_run import make_run

    wide = dataclasses.replace(get_system("cartpole"), action_bound=2.0)
    monkeypatch.setattr(pipeline, "get_system", lambda name, reading=None: wide)
    with pytest.raises(ExportError, match="clips to"):
        pipeline.full_policy(load_run(make_run(tmp_path / "wide")), None, None)
