"""A run directory made on the spot, in the trainer's format (config.json, actor.pt, model.zip),
for tests that must not depend on a trained run.

The actor is an untrained SB3 PPO MlpPolicy (critic [64, 64], ELU) on a batched system (the
cartpole unless ``system`` names another: a built-in name or a dotted module path), with
its weights redrawn larger (seeded) so that hidden units take both ELU branches and the output
reaches the clip limits: parity must not depend on training quality, but it should exercise
every branch.
"""
from __future__ import annotations

from pathlib import Path

import torch


def make_run(run_dir: Path, hidden=(14,), group: str = "both", seed: int = 0,
             system: str = "cartpole", scale_reading: str = "spec") -> Path:
    from stable_baselines3 import PPO

    from plants.batch_env import BatchedTask
    from plants.systems import get_system
    from plants.vec_env import BatchedVecEnv
    from common.actor_file import save_actor
    from training.actor import actor_from_sb3
    from training.config import TrainConfig

    torch.manual_seed(seed)
    env = BatchedVecEnv(BatchedTask(get_system(system, scale_reading), 8,
                                    augmentation_group=group))
    model = PPO("MlpPolicy", env, seed=seed, device="cpu", n_steps=16,
                policy_kwargs=dict(net_arch=dict(pi=list(hidden), vf=[64, 64]),
                                   activation_fn=torch.nn.ELU))
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in list(model.policy.mlp_extractor.policy_net) + [model.policy.action_net]:
            if isinstance(m, torch.nn.Linear):
                m.weight.copy_(torch.randn(m.weight.shape, generator=gen) * 0.5)
                m.bias.copy_(torch.randn(m.bias.shape, generator=gen) * 0.3)
    run_dir.mkdir(parents=True, exist_ok=True)
    model.save(run_dir / "model.zip")
    save_actor(run_dir / "actor.pt", actor_from_sb3(model.policy), system=system,
               augmentation_group=group, scale_reading=scale_reading, activation="elu",
               log_std=model.policy.log_std)
    cfg = TrainConfig(name=run_dir.name, runs_dir=run_dir.parent, system=system,
                      augmentation_group=group, scale_reading=scale_reading,
                      actor_hidden=tuple(hidden), critic_hidden=(64, 64), activation="elu",
                      seed=seed, progress=False, tensorboard=False)
    (run_dir / "config.json").write_text(cfg.to_json())
    return run_dir


def make_actor_run(run_dir: Path, system: str, preset: str | None = None, hidden=(64, 64),
                   group: str = "both", seed: int = 0, gain: float = 0.1) -> Path:
    """A run directory (config.json, actor.pt; no model.zip) with an untrained seeded actor of
    any system, for SIL checks of systems that SB3 is not wired to here (e.g. the quadruped).
    ``gain`` scales the last layer: the presets' initial actor outputs of std ~1, some clipped.
    A preset that normalises observations gets the statistics of a short seeded rollout of the
    actor (as training's running normaliser would have them), so the export folds a real input
    stage."""
    from common.actor_file import build_mlp, save_actor
    from plants.batch_env import make_task
    from plants.systems import get_system
    from training.config import TrainConfig
    from training.presets import PRESETS

    sysdef = get_system(system)
    torch.manual_seed(seed)
    n_in = make_task(sysdef, 1, group, nthread=1, noise=False).observer.dim
    mlp = build_mlp([n_in, *hidden, sysdef.n_action], "elu")
    with torch.no_grad():
        mlp[-1].weight.mul_(gain)
    base = dict(PRESETS[preset]) if preset else {"system": system}
    norm = _rollout_statistics(sysdef, group, mlp, seed) if base.get("obs_normalization") else None
    run_dir.mkdir(parents=True, exist_ok=True)
    save_actor(run_dir / "actor.pt", mlp, system=system, augmentation_group=group,
               activation="elu", log_std=torch.zeros(sysdef.n_action), obs_normalizer=norm)
    base.update(augmentation_group=group, actor_hidden=tuple(hidden), activation="elu",
                seed=seed, progress=False, tensorboard=False)
    cfg = TrainConfig(**base, name=run_dir.name, runs_dir=run_dir.parent)
    (run_dir / "config.json").write_text(cfg.to_json())
    return run_dir


def _rollout_statistics(system, group: str, mlp, seed: int, n_envs: int = 16, steps: int = 60):
    """An ObsNormalizer of the raw observations of a noisy seeded rollout under ``mlp``."""
    import numpy as np

    from common.obs_normalizer import ObsNormalizer
    from plants.batch_env import make_task

    task = make_task(system, n_envs, group, seed=seed, nthread=1)
    task.reset()
    seen = []
    with torch.no_grad():
        for _ in range(steps):
            obs = task.observe()
            seen.append(obs)
            _, term, trunc, _ = task.step(mlp(torch.as_tensor(obs)).numpy().astype(np.float64))
            done = np.flatnonzero(term | trunc)
            if len(done):
                task.reset(done)
    x = np.concatenate(seen).astype(np.float64)
    return ObsNormalizer(x.mean(0), x.var(0), float(len(x)))
