"""The digest of what a trial computes, for a table row that outlives the trial's folder.

A committed results.csv row stands for a trial when the folder is gone (``--carry-over``,
reports/carry.py). Its columns name the group, actor, reward and target, but not the rest of
the recipe (envs per iteration, rollout length, learning rate, critic, ...) or the task (the
MJCF and the plant's constants). Without this digest, retuning the preset or the plant and then
carrying the committed rows over would report the old recipe's figures as the new one's.

The digest covers the trial's whole config as the sweep compares it (``reports.sweep.identity``,
fields added since at their defaults) and the task digest (plants.task_digest), less what is
per trial and judged on its own: the name and seed (the row's trial name holds them) and the
env-step budget (reports.carry's budget rule). ``episode_seconds`` is spelled out as the
system's default when it is None (reports.sweep.identity), so "the default" and its value are
one recipe.
"""
from __future__ import annotations

import hashlib
import json

PER_TRIAL = ("name", "seed", "max_env_steps")
"""config fields a carried row may differ in: its trial name holds name and seed, and the
budget has its own rule"""
DIGEST_CHARS = 16


def recipe_digest(config: dict, task: str) -> str:
    """16 hex digits of sha256 over ``config`` (a trial's identity config; PER_TRIAL fields
    dropped) and its task digest."""
    from reports.sweep import with_defaults

    values = {k: v for k, v in with_defaults(config).items() if k not in PER_TRIAL}
    blob = json.dumps({"config": values, "task": task}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:DIGEST_CHARS]


def trial_recipe(trial_json: dict, task_today: str) -> str:
    """The digest of a trial as its saved trial.json says it ran (a trial.json from before task
    digests were kept counts as today's task, as reports.sweep.trial_states takes it)."""
    return recipe_digest(trial_json["config"], trial_json.get("task", task_today))


def planned_recipe(trial, budget) -> str:
    """The digest of a planned trial under today's preset, budget and task."""
    from pathlib import Path

    from reports.sweep import budget_task_digest, identity, trial_config

    return recipe_digest(identity(trial_config(trial, budget, Path("."))),
                         budget_task_digest(budget))
