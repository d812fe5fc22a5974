"""A run's checkpoint and its metrics rows, readable without loading the model.

``model.zip`` (SB3's file, written atomically) is the checkpoint: it carries its own step count
and, in the attribute ``CHECKPOINT_ATTR``, the run's bookkeeping (wall-clock so far, steps and
wall-clock to the target), so a kill between writing it and ``checkpoint.json`` (a readable copy)
cannot leave the two disagreeing. Rows of ``metrics.csv`` past the checkpoint are trained again
on resume, so they are dropped (``truncate_metrics``)."""
from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path
from typing import Sequence

from common.atomic import atomic_write
from plants.systems import get_system
from training.config import TrainConfig

def metric_fields(success_metrics: Sequence[str], error_metrics: Sequence[str] = (),
                  summary_metrics: Sequence[str] = ()) -> list[str]:
    """metrics.csv's columns for a system with these success metrics (headline first), error
    metrics and summary metrics (both evaluated only)."""
    return (["iteration", "env_steps", "wall_s", "ep_return", "ep_length", "terminated"]
            + [f"train_{m}" for m in success_metrics] + [f"eval_{m}" for m in success_metrics]
            + [f"eval_{m}" for m in error_metrics] + [f"eval_{m}" for m in summary_metrics]
            + ["eval_terminated", "eval_episodes", "learning_rate", "kl", "action_std", "eval_seed"])


METRIC_FIELDS = metric_fields(get_system(TrainConfig.system).success_metrics)
"""the columns for the default system"""
CHECKPOINT_ATTR = "tinypolicy_checkpoint"
"""model attribute SB3 saves in model.zip's ``data``: {wall_s, steps_to_target, wall_to_target,
task_digest, obs_normalizer (when the run normalises observations)}"""


def checkpoint_state(run_dir: Path) -> dict | None:
    """{env_steps, wall_s, steps_to_target, wall_to_target, obs_normalizer (the running
    observation statistics as ``ObsNormalizer.as_json``, or None), task_digest
    (plants.task_digest; None in a checkpoint from before it was kept)} of the run's checkpoint, or None
    when it has none (or only one it cannot read: ``Trainer`` says what is wrong with it)."""
    run_dir = Path(run_dir)
    try:
        with zipfile.ZipFile(run_dir / "model.zip") as zf:
            data = json.loads(zf.read("data"))
        steps = int(data["num_timesteps"])
    except (OSError, zipfile.BadZipFile, KeyError, ValueError, TypeError):
        return None
    state = data.get(CHECKPOINT_ATTR)
    if not isinstance(state, dict):  # a run from before the state was embedded
        state = _read_json(run_dir / "checkpoint.json")
        if state.get("env_steps") != steps:
            state = {"wall_s": last_wall_s(run_dir / "metrics.csv", steps)}
    return {"env_steps": steps, "wall_s": float(state.get("wall_s") or 0.0),
            "steps_to_target": state.get("steps_to_target"),
            "wall_to_target": state.get("wall_to_target"),
            "obs_normalizer": state.get("obs_normalizer"), "task_digest": state.get("task_digest")}


def other_task(run_dir: Path, system: str) -> tuple[str, str] | None:
    """(the checkpoint's task digest, today's) when the run's checkpoint was trained on another
    task than ``system``'s today (plants.task_digest); None when it is the same, or the run has
    no checkpoint or one from before the digest was kept."""
    from plants.task_digest import task_digest

    state = checkpoint_state(run_dir)
    saved = None if state is None else state.get("task_digest")
    today = task_digest(get_system(system))
    return None if saved in (None, today) else (saved, today)


def _read_json(path: Path) -> dict:
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def _rows(metrics_csv: Path) -> list[dict]:
    """The rows that parse (a kill mid-append can leave a partial last line)."""
    try:
        text = Path(metrics_csv).read_text()
    except (OSError, UnicodeDecodeError):
        return []
    rows = []
    for r in csv.DictReader(io.StringIO(text)):
        try:
            int(float(r["env_steps"])), float(r["wall_s"])
        except (KeyError, TypeError, ValueError):
            continue
        if None not in r and None not in r.values():
            rows.append(r)
    return rows


def last_wall_s(metrics_csv: Path, env_steps: int) -> float:
    kept = [r for r in _rows(metrics_csv) if int(float(r["env_steps"])) <= env_steps]
    return float(kept[-1]["wall_s"]) if kept else 0.0


def truncate_metrics(metrics_csv: Path, env_steps: int, columns: Sequence[str] = ()) -> None:
    """Keep the rows up to ``env_steps`` (and drop any that do not parse); ``columns`` the file
    lacks (a run from before they were recorded) are added, empty."""
    if not Path(metrics_csv).is_file():
        return
    kept = [r for r in _rows(metrics_csv) if int(float(r["env_steps"])) <= env_steps]
    with open(metrics_csv, newline="") as f:  # the run's own columns (they follow its system)
        fields = next(csv.reader(f), None) or METRIC_FIELDS
    fields = fields + [c for c in dict.fromkeys(["eval_seed", *columns]) if c not in fields]
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=fields, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(kept)
    atomic_write(metrics_csv, out.getvalue())
