"""The sweep's tables, rebuilt from the trial folders (never edited in place).

``results.csv``: one row per (experiment, config, seed): env steps / wall-clock / iterations to
95% and 99% deterministic pole-stable success (empty when not reached within the budget), the
final evaluation's rates and rail terminations, and whether the "spinning pole" plateau was seen.

``curves.csv``: long format, one row per (experiment, config, seed, iteration) with the columns
of the trial's metrics.csv (training.run.METRIC_FIELDS).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from common.atomic import atomic_path
from common.files import BadFile, read_json
from reports.experiments import THESIS_ITERATION_STEPS, Budget, PlanRow, arch

RESULT_COLUMNS = [
    "experiment", "config", "seed", "trial", "status", "obs", "augmentation_group", "scale_reading", "actor",
    "coupled_reward", "sigma_switch", "target_success", "budget_env_steps",
    "steps_to_95", "wall_to_95", "iterations_to_95", "thesis_iterations_to_95",
    "steps_to_99", "wall_to_99", "env_steps", "wall_s", "iterations",
    "final_pole_stable", "final_pole_vertical", "final_pole_slow", "final_cart_centered",
    "final_terminated", "final_episodes", "best_eval_pole_stable", "train_terminated_last",
    "spinning_plateau", "plateau_from_steps", "plateau_to_steps", "recipe", "run_dir"]
KEYS = ["experiment", "config", "seed"]

# The "spinning pole" plateau (thesis 4.3.2): the policy keeps the cart centred and turns the pole
# over the top again and again, collecting about half the pole-position reward, for hundreds of
# iterations before (or instead of) learning to catch and hold it. The thesis saw it in its
# pole-position reward curve; our metrics log the summed reward per episode, so the curve used is
# the per-step training reward, against the level a pole turning at constant speed with the cart
# at the centre collects under the run's own reward (so coupled rewards get their own level):
PLATEAU_LEVEL = 0.93
"""fraction of that turning-pole level the per-step reward must reach (6.0 of 6.46 uncoupled)"""
PLATEAU_MAX_STABLE = 0.5
"""...while the deterministic pole-stable success stays below this"""
PLATEAU_MIN_STEPS = 2_000_000
"""...for at least this many env steps. Validated on the committed local sweep: every run that
ended its budget below 95% holds it for >= 4.4M steps, every augmented 2x64 and controls-only run
(95% within 2M steps) for <= 1.0M (tests/reports/test_plateau.py)"""
PLATEAU_SMOOTH = 20
"""iterations of the rolling mean over the per-step reward (episodes end in few iterations)"""


def spin_level(coupled_reward: bool = False, sigma_switch: float | None = None,
               system: str = "cartpole") -> float:
    """Per-step reward of a pole turning at constant speed (angle uniform over a turn, 2 pi
    rad/s) with the cart at rest at the centre, under the given reward."""
    from plants.system import TaskParams
    from plants.systems import get_system

    sysdef = get_system(system)
    n = 3600
    state = np.zeros((n, sysdef.n_state))
    state[:, 1] = np.linspace(-np.pi, np.pi, n, endpoint=False)
    state[:, 3] = 2 * np.pi
    params = TaskParams(bool(coupled_reward), float(sigma_switch)) if coupled_reward and sigma_switch \
        else TaskParams()
    return float(sysdef.reward(state, np.zeros((n, sysdef.n_action)), params).mean())


NUMBER = (int, float)
RESULT_KEYS = {"env_steps": int, "wall_s": NUMBER, "reached_target": bool,
               "final": (dict, type(None))}
"""what a trial's result.json must hold (reports and the sweep read it)"""
TRIAL_KEYS = {"config": dict}
METRICS_COLUMNS = ("iteration", "env_steps", "wall_s", "eval_pole_stable", "terminated")


def read_result(path: Path) -> dict:
    return read_json(path, RESULT_KEYS)


def read_trial(path: Path) -> dict:
    d = read_json(path, TRIAL_KEYS)
    if not isinstance(d["config"].get("max_env_steps"), int):
        raise BadFile(f"{path}: config has no integer max_env_steps")
    return d


def read_metrics(run_dir: Path) -> pd.DataFrame | None:
    """A trial's metrics.csv; None when it has none yet (or an empty one), BadFile when it is
    not a metrics table."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        return None
    try:
        df = pd.read_csv(path)
    except pd.errors.EmptyDataError:
        return None
    except (pd.errors.ParserError, UnicodeDecodeError, ValueError) as exc:
        raise BadFile(f"{path}: not a metrics table ({type(exc).__name__})") from None
    if df.empty:
        return None
    missing = [c for c in METRICS_COLUMNS if c not in df]
    if missing:
        raise BadFile(f"{path}: no column {missing[0]!r} (not a metrics.csv of this trainer)")
    if not all(pd.api.types.is_numeric_dtype(df[c]) for c in METRICS_COLUMNS):
        raise BadFile(f"{path}: non-numeric values in {list(METRICS_COLUMNS)}")
    # a resumed run may have re-trained iterations (hard kill after the last checkpoint)
    return df.drop_duplicates("iteration", keep="last").sort_values("iteration").reset_index(drop=True)


def first_crossing(df: pd.DataFrame, level: float) -> tuple[float, float, float] | None:
    """(env_steps, wall_s, iteration) of the first evaluation at or above ``level``."""
    if df is None or "eval_pole_stable" not in df:
        return None
    ev = df[df["eval_pole_stable"].notna() & (df["eval_pole_stable"] >= level - 1e-12)]
    if ev.empty:
        return None
    r = ev.iloc[0]
    return float(r["env_steps"]), float(r["wall_s"]), float(r["iteration"])


def spinning_plateau(df: pd.DataFrame, level: float | None = None) -> tuple[float, float] | None:
    """(from, to) env steps of the longest stretch of evaluations, lasting >= PLATEAU_MIN_STEPS,
    in which the per-step training reward (rolling mean) is at or above ``PLATEAU_LEVEL`` x
    ``level`` (default: the uncoupled turning-pole level) and the deterministic pole-stable
    success below PLATEAU_MAX_STABLE; None if there is none."""
    if df is None or "eval_pole_stable" not in df or "ep_return" not in df:
        return None
    level = spin_level() if level is None else level
    df = df.sort_values("iteration")
    per_step = (df["ep_return"] / df["ep_length"]).rolling(PLATEAU_SMOOTH, min_periods=1).mean()
    ev = df["eval_pole_stable"].notna().to_numpy()
    if not ev.any():
        return None
    flag = ((per_step.to_numpy()[ev] >= PLATEAU_LEVEL * level)
            & (df["eval_pole_stable"].to_numpy()[ev] < PLATEAU_MAX_STABLE))
    steps = df["env_steps"].to_numpy()[ev]
    interval = float(np.median(np.diff(steps))) if len(steps) > 1 else float(steps[0])
    best = None
    start = None
    for i, f in enumerate(list(flag) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            span = (float(steps[start]) - interval, float(steps[i - 1]))  # from the evaluation before
            if span[1] - span[0] >= PLATEAU_MIN_STEPS and (best is None or
                                                           span[1] - span[0] > best[1] - best[0]):
                best = span
            start = None
    return best


def run_spin_level(rec: dict) -> float:
    """The turning-pole level of one results row's reward."""
    return spin_level(bool(rec.get("coupled_reward")), _num(rec.get("sigma_switch")))


def with_plateau(results: pd.DataFrame, curves: pd.DataFrame) -> pd.DataFrame:
    """The plateau columns recomputed from the curves (e.g. the committed tables, when the trial
    folders are not at hand, or after the definition changed)."""
    out = results.copy()
    groups = {k: g for k, g in curves.groupby("trial")} if "trial" in curves else {}
    for i, rec in out.iterrows():
        g = groups.get(rec["trial"])
        plat = spinning_plateau(g.drop_duplicates("iteration", keep="last"), run_spin_level(rec)) \
            if g is not None and rec["status"] == "done" else None
        out.at[i, "spinning_plateau"] = None if g is None else plat is not None
        out.at[i, "plateau_from_steps"], out.at[i, "plateau_to_steps"] = plat or (None, None)
    return out


def _num(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def trial_row(row: PlanRow, run_dir: Path, budget: Budget) -> tuple[dict, pd.DataFrame | None]:
    vals = row.trial.config.values
    rec = {k: None for k in RESULT_COLUMNS}
    rec.update(experiment=row.experiment, config=row.config, seed=row.trial.seed,
               trial=row.trial.name, augmentation_group=vals["augmentation_group"],
               obs="naive" if vals["augmentation_group"] == "none" else "augmented",
               scale_reading=vals.get("scale_reading", "spec"),
               actor=arch(tuple(vals["actor_hidden"])), coupled_reward=vals["coupled_reward"],
               sigma_switch=vals.get("sigma_switch") if vals["coupled_reward"] else None,
               target_success=vals["target_success"], budget_env_steps=budget.env_steps(row.experiment),
               run_dir=str(run_dir))
    marker = Path(run_dir) / "result.json"
    df = read_metrics(run_dir)
    if not marker.is_file():
        rec["status"] = "error" if (Path(run_dir) / "error.txt").is_file() else "missing"
        return rec, None
    res = read_result(marker)
    rec["status"] = "done"
    saved = Path(run_dir) / "trial.json"
    if saved.is_file():  # what it ran, for a row carried over once the folder is gone
        from reports.recipe import budget_task_digest, trial_recipe

        rec["recipe"] = trial_recipe(read_trial(saved), budget_task_digest(budget))
    rec.update(env_steps=res["env_steps"], wall_s=res["wall_s"])
    if df is not None:
        rec["iterations"] = int(df["iteration"].max())
    for level, tag in ((0.95, "95"), (0.99, "99")):
        hit = first_crossing(df, level)
        if hit is not None:
            rec[f"steps_to_{tag}"], rec[f"wall_to_{tag}"] = int(hit[0]), hit[1]
            if tag == "95":
                rec["iterations_to_95"] = int(hit[2])
                rec["thesis_iterations_to_95"] = hit[0] / THESIS_ITERATION_STEPS
    final = res.get("final") or {}
    rates = final.get("rates", {})
    for k in ("pole_stable", "pole_vertical", "pole_slow", "cart_centered"):
        rec[f"final_{k}"] = _num(rates.get(k))
    if final.get("episodes"):
        rec["final_terminated"] = final["terminated"] / final["episodes"]
        rec["final_episodes"] = final["episodes"]
    if df is not None:
        ev = df["eval_pole_stable"].dropna()
        rec["best_eval_pole_stable"] = float(ev.max()) if not ev.empty else None
        term = df["terminated"].dropna()
        rec["train_terminated_last"] = float(term.iloc[-1]) if not term.empty else None
        plat = spinning_plateau(df, run_spin_level(rec))
        rec["spinning_plateau"] = plat is not None
        if plat:
            rec["plateau_from_steps"], rec["plateau_to_steps"] = plat
    return rec, df


def carried_row(row: PlanRow, carried, budget: Budget) -> tuple[dict, pd.DataFrame | None] | None:
    """The committed row and curve standing for a trial without a folder (reports.carry)."""
    rec = carried.row(row.trial) if carried is not None else None
    if rec is None:
        return None
    carried.served.add(row.trial.name)
    out = {k: rec.get(k) for k in RESULT_COLUMNS}
    out.update(scale_reading=row.trial.config.values.get("scale_reading", "spec"),
               budget_env_steps=budget.env_steps(row.experiment))
    df = carried.curve(row.trial.name)
    if df is not None:
        df = df.drop(columns=[k for k in (*KEYS, "trial") if k in df])
    return out, df


def build_tables(sweep_dir: Path, rows: list[PlanRow], budget: Budget,
                 write: bool = True, carried=None) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The tables from the trial folders; with ``carried`` (reports.carry.Carried), a planned
    trial without a finished folder takes its committed row and curve when they match it."""
    sweep_dir = Path(sweep_dir)
    recs, curves = [], []
    cache: dict[str, tuple] = {}
    for row in rows:
        run_dir = sweep_dir / "trials" / row.trial.name
        if row.trial.name not in cache:
            got = None if (run_dir / "result.json").is_file() else carried_row(row, carried, budget)
            cache[row.trial.name] = got or trial_row(row, run_dir, budget)
        rec, df = cache[row.trial.name]
        rec = {**rec, "experiment": row.experiment, "config": row.config,
               "budget_env_steps": budget.env_steps(row.experiment)}
        recs.append(rec)
        if df is not None:
            c = df.copy()
            c.insert(0, "trial", row.trial.name)
            for i, k in enumerate(KEYS):
                c.insert(i, k, rec[k])
            curves.append(c)
    results = pd.DataFrame(recs, columns=RESULT_COLUMNS)
    curves_df = pd.concat(curves, ignore_index=True) if curves else pd.DataFrame(columns=KEYS)
    if write:
        write_tables(sweep_dir, results, curves_df)
    return results, curves_df


def write_tables(sweep_dir: Path, results: pd.DataFrame, curves: pd.DataFrame) -> None:
    sweep_dir.mkdir(parents=True, exist_ok=True)
    for frame, name in ((results, "results.csv"), (curves, "curves.csv")):
        with atomic_path(sweep_dir / name) as tmp:
            frame.to_csv(tmp, index=False)


def summarize(results: pd.DataFrame, experiment: str, column: str = "steps_to_95") -> pd.DataFrame:
    """Per config: seeds finished, reached, min/median/max of ``column`` over seeds, where a seed
    that did not reach counts as +inf (so a median over mostly failed seeds is 'not reached')."""
    out = []
    sub = results[results["experiment"] == experiment]
    for config, g in sub.groupby("config", sort=False):
        done = g[g["status"] == "done"]
        vals = np.array([np.inf if pd.isna(v) else float(v) for v in done[column]])
        n_ok = int(np.isfinite(vals).sum())
        out.append({"config": config, "seeds": len(g), "finished": len(done), "reached": n_ok,
                    "min": float(vals.min()) if len(vals) else np.nan,
                    "median": float(np.median(vals)) if len(vals) else np.nan,
                    "max": float(vals.max()) if len(vals) else np.nan})
    return pd.DataFrame(out, columns=["config", "seeds", "finished", "reached", "min", "median", "max"])
