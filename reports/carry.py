"""Trials carried over from a report's committed tables, so that a sweep which adds seeds or
experiments need not re-run the trials an earlier sweep already finished.

A committed report folder (``reports/cartpole``) holds ``results.csv`` and ``curves.csv.gz`` but
not the trial folders. ``python -m reports sweep --carry-over reports/cartpole`` skips every
planned trial that has no folder in the sweep and whose row in those tables matches it: same
name, finished, the same recipe digest (reports/recipe.py: the whole config and the task, so a
retuned preset or plant is not carried), and the same observation group, scale reading, actor,
reward and target, with an env-step budget it needs no more steps of (it reached its target
within the planned budget, or ran exactly that budget). The tables then take those trials' rows
and curves from the committed ones; the report lists them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from common.cli import UserError
from reports.experiments import Trial, arch


class CarryError(UserError, ValueError):
    """Committed tables that cannot be carried over; the message says why."""


@dataclass
class Carried:
    """The committed rows (one per trial) and curves of a report folder."""

    source: Path
    results: pd.DataFrame
    curves: pd.DataFrame
    budget: object
    """the planned trials' Budget (reports.experiments), whose recipe a row must have"""
    served: set[str] = field(default_factory=set)
    """the trials whose committed rows the tables took (reports.tables.carried_row)"""

    def row(self, trial: Trial) -> dict | None:
        """The committed row standing for ``trial``, or None when there is none that matches."""
        hit = self.results[self.results["trial"] == trial.name]
        if hit.empty:
            return None
        rec = hit.iloc[0].to_dict()
        return rec if matches(rec, trial, self.budget) else None

    def curve(self, name: str) -> pd.DataFrame | None:
        c = self.curves[self.curves["trial"] == name] if "trial" in self.curves else None
        if c is None or c.empty:
            return None
        return c.drop_duplicates("iteration", keep="last").reset_index(drop=True)


def load(folder: Path, budget) -> Carried:
    """The committed tables of ``folder``, to stand for trials of ``budget``."""
    folder = Path(folder)
    paths = {n: folder / n for n in ("results.csv", "curves.csv.gz")}
    for p in paths.values():
        if not p.is_file():
            raise CarryError(f"--carry-over {folder}: no {p.name} there to carry trials over from")
    try:
        results = pd.read_csv(paths["results.csv"])
        curves = pd.read_csv(paths["curves.csv.gz"])
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError, OSError,
            EOFError) as exc:
        raise CarryError(f"--carry-over {folder}: unreadable tables ({type(exc).__name__})") from None
    need = {"trial", "status", "augmentation_group", "actor", "coupled_reward", "sigma_switch",
            "target_success", "budget_env_steps", "env_steps", "steps_to_95", "steps_to_99",
            "recipe"}
    missing = sorted(need - set(results.columns))
    if missing:
        why = (" (its rows were written before recipe digests: what they ran cannot be checked "
               "against today's preset and task, so none is carried; run the sweep)"
               if missing == ["recipe"] else "")
        raise CarryError(f"--carry-over {folder}: results.csv has no column {missing[0]!r}{why}")
    results = results.drop_duplicates("trial", keep="first").reset_index(drop=True)
    return Carried(folder, results, curves, budget)


def _num(v) -> float | None:
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def matches(rec: dict, trial: Trial, budget) -> bool:
    """Whether a committed row is the planned trial (of ``budget``), and needs no more steps
    for its budget."""
    from reports.recipe import planned_recipe

    v = trial.config.values
    if rec.get("status") != "done" or rec.get("recipe") != planned_recipe(trial, budget):
        return False
    reading = rec.get("scale_reading")
    reading = "spec" if reading is None or (isinstance(reading, float) and math.isnan(reading)) \
        else reading
    sigma_ok = (not v["coupled_reward"]) or (
        _num(rec.get("sigma_switch")) is not None
        and math.isclose(float(rec["sigma_switch"]), float(v["sigma_switch"]), rel_tol=1e-9))
    target = v["target_success"]
    same = (rec["augmentation_group"] == v["augmentation_group"]
            and rec["actor"] == arch(tuple(v["actor_hidden"]))
            and bool(rec["coupled_reward"]) == bool(v["coupled_reward"]) and sigma_ok
            and reading == v.get("scale_reading", "spec")
            and (_num(rec["target_success"]) is None) == (target is None)
            and (target is None or math.isclose(float(rec["target_success"]), target)))
    if not same:
        return False
    ran = int(rec["env_steps"])
    hit = None if target is None else _num(rec.get(f"steps_to_{round(target * 100)}"))
    if hit is not None:  # it stopped at its target: valid for any budget it stopped within
        return ran <= trial.max_env_steps
    return int(rec["budget_env_steps"]) == trial.max_env_steps
