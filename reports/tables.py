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
    "experiment", "config", "seed", "trial", "status", "obs", "augmentation_group", "actor",
    "coupled_reward", "sigma_switch", "target_success", "budget_env_steps",
    "steps_to_95", "wall_to_95", "iterations_to_95", "thesis_iterations_to_95",
    "steps_to_99", "wall_to_99", "env_steps", "wall_s", "iterations",
    "final_pole_stable", "final_pole_vertical", "final_pole_slow", "final_cart_centered",
    "final_terminated", "final_episodes", "best_eval_pole_stable", "train_terminated_last",
    "spinning_plateau", "plateau_from_steps", "plateau_to_steps", "run_dir"]
KEYS = ["experiment", "config", "seed"]

# The "spinning pole" plateau (thesis 4.3.2): the deterministic policy keeps the cart on the rail
# but the pole is still moving fast at time-out, for a stretch of evaluations, before (or
# instead of) swinging up and holding. The thesis shows it in a reward curve; we define it on
# our evaluation rates (a heuristic, stated in the report):
PLATEAU_MIN_EVALS = 3
PLATEAU_MAX_STABLE = 0.10
PLATEAU_MAX_TERMINATED = 0.10
PLATEAU_MIN_FAST = 0.80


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


def spinning_plateau(df: pd.DataFrame) -> tuple[float, float] | None:
    """(from, to) env steps of the longest run of >= PLATEAU_MIN_EVALS evaluations that show
    the spinning pole, or None."""
    if df is None or "eval_pole_slow" not in df:
        return None
    ev = df[df["eval_pole_stable"].notna()]
    if ev.empty:
        return None
    flag = ((ev["eval_pole_stable"] <= PLATEAU_MAX_STABLE)
            & (ev["eval_terminated"] <= PLATEAU_MAX_TERMINATED)
            & ((1 - ev["eval_pole_slow"]) >= PLATEAU_MIN_FAST)).to_numpy()
    steps = ev["env_steps"].to_numpy()
    best, start = None, None
    for i, f in enumerate(list(flag) + [False]):
        if f and start is None:
            start = i
        elif not f and start is not None:
            if i - start >= PLATEAU_MIN_EVALS and (best is None or i - start > best[1] - best[0]):
                best = (start, i)
            start = None
    if best is None:
        return None
    return float(steps[best[0]]), float(steps[best[1] - 1])


def _num(v):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else v


def trial_row(row: PlanRow, run_dir: Path, budget: Budget) -> tuple[dict, pd.DataFrame | None]:
    vals = row.trial.config.values
    rec = {k: None for k in RESULT_COLUMNS}
    rec.update(experiment=row.experiment, config=row.config, seed=row.trial.seed,
               trial=row.trial.name, augmentation_group=vals["augmentation_group"],
               obs="naive" if vals["augmentation_group"] == "none" else "augmented",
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
        plat = spinning_plateau(df)
        rec["spinning_plateau"] = plat is not None
        if plat:
            rec["plateau_from_steps"], rec["plateau_to_steps"] = plat
    return rec, df


def build_tables(sweep_dir: Path, rows: list[PlanRow], budget: Budget,
                 write: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    sweep_dir = Path(sweep_dir)
    recs, curves = [], []
    cache: dict[str, tuple] = {}
    for row in rows:
        run_dir = sweep_dir / "trials" / row.trial.name
        if row.trial.name not in cache:
            cache[row.trial.name] = trial_row(row, run_dir, budget)
        rec, df = cache[row.trial.name]
        rec = {**rec, "experiment": row.experiment, "config": row.config}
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
