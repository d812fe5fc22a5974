"""What a sweep trial is: its TrainConfig, the part of it that changes what it computes, and the
digest of that for a table row that outlives the trial's folder.

The sweep compares a trial's saved ``trial.json`` with the plan (``identity``, ``with_defaults``:
reports/sweep.py). A committed results.csv row stands for a trial when the folder is gone
(``--carry-over``, reports/carry.py); its columns name the group, actor, reward and target, but
not the rest of the recipe (envs per iteration, rollout length, learning rate, critic, ...) or
the task (the MJCF and the plant's constants). Without ``recipe_digest``, retuning the preset or
the plant and then carrying the committed rows over would report the old recipe's figures as the
new one's.

The digest covers the trial's whole config as the sweep compares it and the task digest
(plants.task_digest), less what is per trial and judged on its own: the name and seed (the row's
trial name holds them) and the env-step budget (reports.carry's budget rule).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from reports.experiments import Budget, Trial

NOT_IDENTITY = ("runs_dir", "resume", "progress", "tensorboard", "sim_threads", "torch_threads",
                "preset")
"""config keys that do not change what a trial computes (the preset is a name for values that
are compared one by one)"""
PER_TRIAL = ("name", "seed", "max_env_steps")
"""config fields a carried row may differ in: its trial name holds name and seed, and the
budget has its own rule"""
DIGEST_CHARS = 16


def trial_config(trial: Trial, budget: Budget, sweep_dir: Path):
    """The TrainConfig of a trial: preset, then experiment and budget values, then sweep fixtures."""
    from training.config import TrainConfig
    from training.presets import PRESETS

    values = {**PRESETS[budget.preset], "preset": budget.preset, **trial.train_values(budget),
              "runs_dir": Path(sweep_dir).absolute() / "trials", "name": trial.name,
              "torch_threads": 1, "sim_threads": 1, "progress": False, "tensorboard": False}
    return TrainConfig(**values).validate()


def identity(cfg) -> dict:
    """What ``cfg`` computes: its fields less NOT_IDENTITY."""
    d = json.loads(cfg.to_json())
    for k in NOT_IDENTITY:
        d.pop(k, None)
    return _resolved(d)


def _resolved(d: dict) -> dict:
    """``d`` with ``episode_seconds`` None (the system's default) spelled out: TrainConfig's
    default was 10.0 before the quadruped made it per system, so a cartpole trial saved then
    and one planned today are the same trial."""
    if d.get("episode_seconds") is None and d.get("system") is not None:
        from plants.systems import get_system

        d["episode_seconds"] = float(get_system(d["system"]).default_episode_seconds)
    return d


def with_defaults(old: dict) -> dict:
    """A trial's saved config with the fields added to TrainConfig since it ran, at their
    defaults (a new field's default keeps the behaviour it had before the field existed)."""
    from training.config import TrainConfig

    merged = {**identity(TrainConfig()), **old}
    return _resolved({k: v for k, v in merged.items() if k not in NOT_IDENTITY})


def budget_task_digest(budget: Budget) -> str:
    """The digest of the task the budget's trials train on (plants.task_digest). A trial.json
    from before it was kept has none and is taken as trained on today's task."""
    from plants.systems import get_system
    from plants.task_digest import task_digest

    return task_digest(get_system(budget.system))


def recipe_digest(config: dict, task: str) -> str:
    """16 hex digits of sha256 over ``config`` (a trial's identity config; PER_TRIAL fields
    dropped) and its task digest."""
    values = {k: v for k, v in with_defaults(config).items() if k not in PER_TRIAL}
    blob = json.dumps({"config": values, "task": task}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:DIGEST_CHARS]


def trial_recipe(trial_json: dict, task_today: str) -> str:
    """The digest of a trial as its saved trial.json says it ran (a trial.json from before task
    digests were kept counts as today's task, as reports.sweep.trial_states takes it)."""
    return recipe_digest(trial_json["config"], trial_json.get("task", task_today))


def planned_recipe(trial: Trial, budget: Budget) -> str:
    """The digest of a planned trial under today's preset, budget and task."""
    return recipe_digest(identity(trial_config(trial, budget, Path("."))),
                         budget_task_digest(budget))
