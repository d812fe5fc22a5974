"""A quadruped run's saved policy on fresh episodes, per episode: what the quadruped report's
scatter and ``make bench-quadruped`` read (never metrics.csv's own evaluations).

``evaluate_run(run_dir, episodes, seed)`` loads config.json and actor.pt (training.evaluate's
``load_run_policy``: the actor with its frozen observation normaliser), runs ``episodes``
deterministic episodes of the run's own length from ``seed`` and returns the per-episode table
(commanded height, highest apex, apex error, the per-jump mean apex and error, accurate jump,
terminated) and its summary: accurate-jump rate (terminated episodes fail, Table 2.11), median
and mean apex error over the episodes with an apex, the apex-vs-command slope
(plants.systems.quadruped.apex_slope), the same two of the typical jump (each episode's mean
over its jumps: the highest apex is biased by the hop-to-hop spread, quadruped.py says why) and
the terminated share. ``run_info`` says how far the run trained (env steps, training wall-clock)
and whether it finished its budget.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

EPISODE_COLUMNS = ("z_cmd", "apex_z", "apex_error", "jumps", "jump_z", "jump_error",
                   "jump_std", "accurate_jump", "terminated")
"""the per-episode table; a cached table with other columns is evaluated again"""
FRESH_SEED = 12345
"""the trainer draws its evaluation seeds from ``eval_seed`` and the iteration, never 12345
itself (training/evaluate.py), so these episodes are fresh for any run"""


@dataclass
class FreshEval:
    episodes: "object"
    """pandas DataFrame: z_cmd, apex_z, apex_error, jumps, jump_z, jump_error, jump_std,
    accurate_jump, terminated (one row each)"""
    seed: int

    @property
    def n(self) -> int:
        return len(self.episodes)

    @property
    def accurate_jump(self) -> float:
        return float(self.episodes["accurate_jump"].mean())

    @property
    def apex_error_median(self) -> float:
        return self._over_episodes("apex_error", "median")

    @property
    def apex_error_mean(self) -> float:
        return self._over_episodes("apex_error", "mean")

    @property
    def slope(self) -> float:
        return self._slope("apex_z")

    @property
    def jump_error_median(self) -> float:
        return self._over_episodes("jump_error", "median")

    @property
    def jump_scatter_median(self) -> float:
        """median over episodes of the hop-to-hop std of their jumps (m)"""
        return self._over_episodes("jump_std", "median")

    @property
    def jump_slope(self) -> float:
        return self._slope("jump_z")

    def _over_episodes(self, column: str, how: str) -> float:
        """median or mean of ``column`` over the episodes that have it (NaN: none has, or a
        table from before the column was kept)."""
        if column not in self.episodes:
            return math.nan
        e = self.episodes[column].dropna()
        return float(getattr(e, how)()) if len(e) else math.nan

    def _slope(self, column: str) -> float:
        from plants.systems.quadruped import apex_slope

        return apex_slope(self.episodes[column].to_numpy(float),
                          self.episodes["z_cmd"].to_numpy(float))

    @property
    def terminated(self) -> float:
        return float(self.episodes["terminated"].mean())

    def summary(self) -> dict:
        return {"eval_episodes": self.n, "eval_seed": self.seed,
                "accurate_jump": self.accurate_jump, "apex_error_median": self.apex_error_median,
                "apex_error_mean": self.apex_error_mean, "apex_slope": self.slope,
                "jump_error_median": self.jump_error_median, "jump_slope": self.jump_slope,
                "jump_scatter_median": self.jump_scatter_median,
                "terminated": self.terminated}


def actor_digest(run_dir: Path) -> str:
    return hashlib.sha256((Path(run_dir) / "actor.pt").read_bytes()).hexdigest()[:16]


def evaluate_run(run_dir: Path, episodes: int = 256, seed: int = FRESH_SEED,
                 nthread: int = 1) -> FreshEval:
    import pandas as pd

    from training.evaluate import evaluate_policy, load_run_policy, mlp_policy

    run = load_run_policy(Path(run_dir))
    if run.system.name != "quadruped":
        raise ValueError(f"{run_dir}: a {run.system.name} run, not a quadruped one")
    per: dict = {}
    evaluate_policy(mlp_policy(run.mlp, run.system.action_bound), run.system, run.group,
                    episodes=episodes, seed=seed, episode_steps=run.episode_steps, task=run.task,
                    nthread=nthread, per_episode=per)
    df = pd.DataFrame({k: np.asarray(per[k]) for k in
                       EPISODE_COLUMNS})
    df["accurate_jump"] = df["accurate_jump"].astype(bool)
    df["terminated"] = df["terminated"].astype(bool)
    return FreshEval(df, seed)


def cached_evaluation(run_dir: Path, cache_dir: Path, name: str, episodes: int,
                      seed: int = FRESH_SEED, nthread: int = 1) -> FreshEval:
    """``evaluate_run``, kept in ``cache_dir/<name>.csv.gz`` with the actor's digest beside it
    (a report rebuilt without new training evaluates nothing again; a new actor.pt is)."""
    import pandas as pd

    cache_dir = Path(cache_dir)
    csv, meta = cache_dir / f"{name}.csv.gz", cache_dir / f"{name}.json"
    key = {"actor": actor_digest(run_dir), "episodes": episodes, "seed": seed,
           "columns": list(EPISODE_COLUMNS)}
    if csv.is_file() and meta.is_file():
        try:
            if json.loads(meta.read_text()) == key:
                return FreshEval(pd.read_csv(csv), seed)
        except (ValueError, OSError):
            pass
    ev = evaluate_run(run_dir, episodes, seed, nthread=nthread)
    cache_dir.mkdir(parents=True, exist_ok=True)
    from common.atomic import atomic_path, atomic_write

    with atomic_path(csv) as tmp:
        ev.episodes.to_csv(tmp, index=False, compression="gzip")
    atomic_write(meta, json.dumps(key))
    return ev


def run_info(run_dir: Path) -> dict:
    """env_steps, wall_s (training wall-clock, evaluations included, over all its sessions),
    max_env_steps, finished (result.json, or the checkpoint at its budget), group, seed."""
    run_dir = Path(run_dir)
    cfg = json.loads((run_dir / "config.json").read_text())
    info = {"group": cfg.get("augmentation_group"), "seed": cfg.get("seed"),
            "max_env_steps": cfg.get("max_env_steps"), "env_steps": None, "wall_s": None,
            "finished": False, "system": cfg.get("system")}
    res, ck = run_dir / "result.json", run_dir / "checkpoint.json"
    if res.is_file():
        r = json.loads(res.read_text())
        info.update(env_steps=r.get("env_steps"), wall_s=r.get("wall_s"), finished=True)
    elif ck.is_file():
        c = json.loads(ck.read_text())
        info.update(env_steps=c.get("env_steps"), wall_s=c.get("wall_s"))
        info["finished"] = bool(info["max_env_steps"] and info["env_steps"]
                                and info["env_steps"] >= info["max_env_steps"])
    return info
