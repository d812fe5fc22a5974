"""A small run directory for the SIL tests, in the trainer's format: config.json, actor.pt
(training/actor.py) and model.zip, from a randomly initialised SB3 PPO MlpPolicy with
pi=[14], vf=[64, 64], ELU on the batched cartpole. SB3 initialises the action head with gain
0.01; it is scaled up so that the commands span the +-4 N range and the comparison of the tiers
exercises the whole network, clipping included."""
from __future__ import annotations

import json
from pathlib import Path

import torch


def make_fixture_run(run_dir: Path, seed: int = 0, head_gain: float = 300.0) -> Path:
    from stable_baselines3 import PPO

    from sim.batch_env import BatchedTask
    from sim.systems import get_system
    from sim.vec_env import BatchedVecEnv
    from training.actor import actor_from_sb3, save_actor

    run_dir.mkdir(parents=True, exist_ok=True)
    env = BatchedVecEnv(BatchedTask(get_system("cartpole"), 8, augmentation_group="both"))
    model = PPO("MlpPolicy", env, seed=seed, n_steps=12, batch_size=48, device="cpu",
                policy_kwargs={"net_arch": {"pi": [14], "vf": [64, 64]},
                               "activation_fn": torch.nn.ELU})
    with torch.no_grad():
        model.policy.action_net.weight.mul_(head_gain)
    model.save(run_dir / "model.zip")
    save_actor(run_dir / "actor.pt", actor_from_sb3(model.policy), system="cartpole",
               augmentation_group="both", activation="elu", log_std=model.policy.log_std)
    (run_dir / "config.json").write_text(json.dumps(
        {"system": "cartpole", "augmentation_group": "both", "fixture": True}, indent=2))
    return run_dir
