"""Carrying trials over from a report's committed tables (reports/carry.py): a sweep that adds seeds
or experiments runs only the trials the tables do not already stand for, the tables and the
report take the committed rows, and a row that is not the planned trial is not carried."""
import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from reports import carry, thesis
from reports.experiments import BUDGETS, plan, unique_trials
from reports.sweep import trial_states
from reports.tables import build_tables
from tests.reports.synthetic import write_trial

QUICK = dataclasses.replace(BUDGETS["quick"], max_env_steps=10_000, scale_actor=None)
"""the smoke budget, with room for the synthetic runs' 3,000 steps"""
COMMITTED = Path(__file__).resolve().parents[2] / "reports" / "cartpole"


def _committed_report(folder: Path, rows, sweep_dir: Path) -> None:
    """A report folder's committed tables, as `make report` leaves them, for ``rows``' trials."""
    states = trial_states(QUICK, rows, sweep_dir)
    for t in unique_trials(rows):
        write_trial(sweep_dir / "trials" / t.name, [0.5, 0.97, 0.99])
        (sweep_dir / "trials" / t.name / "trial.json").write_text(states[t.name].trial_json)
    results, curves = build_tables(sweep_dir, rows, QUICK, write=False)
    folder.mkdir(parents=True)
    results.to_csv(folder / "results.csv", index=False)
    curves.to_csv(folder / "curves.csv.gz", index=False, compression="gzip")


def test_the_committed_tables_stand_for_every_trial_of_the_local_plan_they_hold():
    """Each committed trial keeps its name in today's plan and is carried (its row matches);
    the plan's other trials are left to run, and the sweep's trial folders need not exist."""
    local = BUDGETS["local"]
    states = trial_states(local, plan(local), Path("/nonexistent-sweep"), carry.load(COMMITTED, local))
    carried = {n for n, s in states.items() if s.status == "carried"}
    committed = set(pd.read_csv(COMMITTED / "results.csv")["trial"])
    assert committed <= set(states) and carried == committed
    assert {s.status for n, s in states.items() if n not in carried} <= {"todo"}
    assert "none-3x32-t95-s0" in carried  # capacity's trial, reached 95% within the larger budget


def test_a_row_that_is_not_the_planned_trial_is_not_carried(tmp_path):
    rows = plan(QUICK, ("speed",))
    _committed_report(tmp_path / "report", rows, tmp_path / "old")
    c = carry.load(tmp_path / "report", QUICK)
    trial = unique_trials(rows)[0]
    assert c.row(trial) is not None
    other = dataclasses.replace(trial.config, overrides=tuple(
        (k, (8, 8) if k == "actor_hidden" else v) for k, v in trial.config.overrides))
    assert c.row(dataclasses.replace(trial, config=other)) is None  # same name, another actor
    # a trial that ran its whole (smaller) budget without its target needs more steps: not carried
    c.results.loc[c.results["trial"] == trial.name, ["steps_to_95", "steps_to_99"]] = math.nan
    assert c.row(dataclasses.replace(trial, max_env_steps=trial.max_env_steps * 2)) is None
    assert c.row(trial) is not None  # ... but stands for the same budget
    c.results.loc[c.results["trial"] == trial.name, "status"] = "missing"
    assert c.row(trial) is None


def test_a_row_of_another_recipe_or_task_is_not_carried(tmp_path, monkeypatch):
    """The row's columns are the same, but the preset was retuned (envs per iteration), or the
    plant's constants changed (its task digest): the committed row is not that trial."""
    rows = plan(QUICK, ("speed",))
    _committed_report(tmp_path / "report", rows, tmp_path / "old")
    trial = unique_trials(rows)[0]
    retuned = dataclasses.replace(QUICK, trainer={**QUICK.trainer, "n_envs": 64})
    assert carry.load(tmp_path / "report", QUICK).row(trial) is not None
    assert carry.load(tmp_path / "report", retuned).row(trial) is None
    from plants.systems import cartpole

    monkeypatch.setattr(cartpole, "FORCE_LIMIT", cartpole.FORCE_LIMIT * 2)
    assert carry.load(tmp_path / "report", QUICK).row(trial) is None


def test_committed_tables_without_recipe_digests_are_refused(tmp_path):
    rows = plan(QUICK, ("speed",))
    _committed_report(tmp_path / "report", rows, tmp_path / "old")
    res = pd.read_csv(tmp_path / "report" / "results.csv").drop(columns="recipe")
    res.to_csv(tmp_path / "report" / "results.csv", index=False)
    with pytest.raises(carry.CarryError, match="before recipe digests"):
        carry.load(tmp_path / "report", QUICK)


def test_tables_take_the_committed_rows_for_carried_trials_only(tmp_path):
    rows = plan(QUICK, ("speed",))
    _committed_report(tmp_path / "report", rows, tmp_path / "old")
    c = carry.load(tmp_path / "report", QUICK)
    bigger = plan(QUICK, ("speed", "scale"))  # adds the swapped reading's trial
    states = trial_states(QUICK, bigger, tmp_path / "new", c)
    todo = [n for n, s in states.items() if s.status == "todo"]
    assert todo == ["both-1x14-swapped-t99-s0"]
    write_trial(tmp_path / "new" / "trials" / todo[0], [0.2, 0.96])
    results, curves = build_tables(tmp_path / "new", bigger, QUICK, write=False, carried=c)
    assert (results["status"] == "done").all()
    assert set(curves["trial"]) == {r.trial.name for r in bigger}
    swapped = results[results["trial"] == todo[0]].iloc[0]
    assert swapped["scale_reading"] == "swapped" and swapped["steps_to_95"] == 2000
    naive = results[(results["experiment"] == "speed") & (results["obs"] == "naive")].iloc[0]
    assert naive["steps_to_95"] == 2000 and naive["steps_to_99"] == 3000  # the committed row
    # without the committed tables the same trials are missing, not invented
    bare, _ = build_tables(tmp_path / "new", bigger, QUICK, write=False)
    assert set(bare.loc[bare["status"] == "missing", "trial"]) == {r.trial.name for r in rows}


@pytest.mark.parametrize("damage", ["absent", "garbage", "no-column"])
def test_unusable_committed_tables_are_one_clear_error(damage, tmp_path):
    d = tmp_path / "report"
    d.mkdir()
    if damage != "absent":
        (d / "results.csv").write_text("trial,status\nx,done\n" if damage == "no-column"
                                       else "\x00\x01 not a table \"\n,,\"")
        pd.DataFrame({"trial": ["x"]}).to_csv(d / "curves.csv.gz", index=False, compression="gzip")
    with pytest.raises(carry.CarryError, match="--carry-over"):
        carry.load(d, QUICK)


def _arm_rows(experiment, arms):
    return pd.DataFrame([dict(experiment=experiment, config=name, seed=s, status="done", obs=obs,
                              augmentation_group=group, scale_reading=reading, actor="3x32",
                              steps_to_95=v, env_steps=10_000_000 if math.isinf(v) else v)
                         for name, obs, group, reading, vals in arms for s, v in enumerate(vals)])


def test_architecture_control_is_judged_against_the_headline_ratio():
    """The committed standalone runs' case: 0.56 at 3x32 with p = 0.008 is a smaller effect than
    the thesis's 0.19, decided (5 seeds), not reproduced (size)."""
    aug = [1.47e6, 1.47e6, 1.47e6, 1.80e6, 1.15e6]
    nai = [2.95e6, 2.13e6, 3.93e6, 2.62e6, 2.46e6]
    res = _arm_rows("architecture", [("a", "augmented", "both", "spec", aug),
                                     ("n", "naive", "none", "spec", nai)])
    (c,) = thesis.compare_architecture(res)
    assert c.reproduced is False and "smaller" in c.verdict and c.p_value < 0.01
    assert "ratio 0.56" in c.ours
    (two,) = thesis.compare_architecture(res[res["seed"] < 2])
    assert two.reproduced is None and two.verdict.startswith("Open: fewer than 5 seeds")


def test_scale_readings_decide_only_with_five_seeds_and_p_below_alpha():
    fast, slow = [1e6, 1.1e6, 1.2e6, 1.3e6, 1.4e6], [3e6, 3.5e6, 4e6, 5e6, np.inf]
    res = _arm_rows("scale", [("d spec", "augmented", "dynamics", "spec", slow),
                              ("d swapped", "augmented", "dynamics", "swapped", fast)])
    (row,) = thesis.compare_readings(res)
    assert row.faster == "swapped" and row.p_value < 0.01 and "swapped reading learns faster" in row.verdict
    (row,) = thesis.compare_readings(res[res["seed"] < 4])
    assert row.faster is None and row.verdict.startswith("Open: fewer than 5 seeds")
    mixed = _arm_rows("scale", [("s", "augmented", "both", "spec", [1e6, 3e6, 2e6, 5e6, 4e6]),
                                ("w", "augmented", "both", "swapped", [1.5e6, 2.5e6, 3.5e6, 4.5e6, 6e6])])
    (row,) = thesis.compare_readings(mixed)
    assert row.faster is None and "do not differ" in row.verdict
    # a spec row written before the column existed reads as the spec reading
    res.loc[res["scale_reading"] == "spec", "scale_reading"] = np.nan
    assert thesis.compare_readings(res)[0].faster == "swapped"
