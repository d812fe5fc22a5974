"""Runs trained for a few hundred steps, for tests of what comes after training (their policy
is not good; their files are the trainer's own)."""
from pathlib import Path


def tiny_quadruped_run(runs_dir: Path, name: str = "quad") -> Path:
    """The quadruped-aug preset over 256 env steps of 0.2 s episodes (about half a minute)."""
    from training.config import TrainConfig
    from training.presets import PRESETS
    from training.run import Trainer

    cfg = TrainConfig(**{**PRESETS["quadruped-aug"], "n_envs": 16, "n_steps": 8,
                         "n_minibatches": 2, "max_env_steps": 16 * 8 * 2, "eval_episodes": 4,
                         "screen_episodes": 4, "episode_seconds": 0.2, "progress": False,
                         "tensorboard": False, "sim_threads": 1},
                      name=name, runs_dir=runs_dir)
    return Trainer(cfg).run().run_dir
