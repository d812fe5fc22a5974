"""Tables, figures and REPORT.md from synthetic trial folders (no training)."""
import math

import pandas as pd
import pytest

from reports import figures
from reports.experiments import BUDGETS, EXPERIMENT_KEYS, plan, unique_trials
from reports.report import write_report
from reports.figures import band
from reports.tables import build_tables, first_crossing, spinning_plateau, summarize
from tests.reports.synthetic import fake_metrics, write_trial

QUICK = BUDGETS["quick"]


def curve_for(name: str) -> list[float]:
    """Augmented trials learn in 3 iterations, naive ones never reach 95%."""
    if name.startswith("both"):
        return [0.1, 0.5, 0.96, 0.99]
    return [0.0, 0.1, 0.2, 0.4, 0.5, 0.6]


def make_sweep(tmp_path):
    rows = plan(QUICK)
    for t in unique_trials(rows):
        write_trial(tmp_path / "trials" / t.name, curve_for(t.name))
    return rows


def test_first_crossing_and_plateau():
    df = fake_metrics([0.1, 0.5, 0.96, 0.99], steps_per_it=100)
    assert first_crossing(df, 0.95) == (300.0, 6.0, 3.0)
    assert first_crossing(df, 0.995) is None


def _turning(n_low: int, per_step: float, steps_per_it: int = 100_000):
    """n_low iterations at ``per_step`` reward with no success, then the pole is held."""
    df = fake_metrics([0.0] * n_low + [0.97, 0.99], steps_per_it=steps_per_it)
    df["ep_length"] = 600.0
    df["ep_return"] = [600 * per_step] * n_low + [600 * 8.5] * 2
    return df


def test_plateau_needs_the_turning_pole_level_for_two_million_steps():
    """Per-step reward 6.3 (>= 0.93 x 6.46) without success for 25 x 100k steps: a plateau, from
    the evaluation before the first flagged one; 15 iterations (1.5M) are too short; a reward of
    5 (the pole not going over the top) is no plateau."""
    assert spinning_plateau(_turning(25, 6.3)) == (0.0, 2_500_000.0)
    assert spinning_plateau(_turning(15, 6.3)) is None
    assert spinning_plateau(_turning(25, 5.0)) is None
    assert spinning_plateau(_turning(25, 5.0), level=5.2) is not None  # a coupled reward's level


def test_tables_one_row_per_experiment_config_seed(tmp_path):
    rows = make_sweep(tmp_path)
    results, curves = build_tables(tmp_path, rows, QUICK)
    assert len(results) == len(rows)
    assert (tmp_path / "results.csv").is_file() and (tmp_path / "curves.csv").is_file()
    sp = results[results["experiment"] == "speed"].set_index("config")
    assert sp.loc["augmented (both)", "steps_to_95"] == 3000
    assert sp.loc["augmented (both)", "steps_to_99"] == 4000
    assert sp.loc["augmented (both)", "iterations_to_95"] == 3
    assert pd.isna(sp.loc["naive", "steps_to_95"]) and sp.loc["naive", "final_pole_stable"] == 0.6
    assert set(curves["experiment"]) == set(EXPERIMENT_KEYS)
    assert len(curves[(curves["experiment"] == "speed") & (curves["config"] == "naive")]) == 6
    s = summarize(results, "speed").set_index("config")
    assert s.loc["augmented (both)", "median"] == 3000 and math.isinf(s.loc["naive", "median"])


def test_missing_trial_is_reported_not_hidden(tmp_path):
    rows = make_sweep(tmp_path)
    import shutil

    shutil.rmtree(tmp_path / "trials" / rows[0].trial.name)
    results, _ = build_tables(tmp_path, rows, QUICK)
    assert results.iloc[0]["status"] == "missing"


def test_band_holds_a_stopped_run_at_its_last_value():
    a = fake_metrics([0.2, 0.96]).assign(seed=0)
    b = fake_metrics([0.0, 0.2, 0.4, 0.6]).assign(seed=1)
    bd = band(pd.concat([a, b]), "eval_pole_stable")
    assert bd["env_steps"].tolist() == [1000, 2000, 3000, 4000]
    assert bd["max"].tolist() == [0.2, 0.96, 0.96, 0.96]
    assert bd["min"].tolist() == [0.0, 0.2, 0.4, 0.6]
    assert bd["n"].tolist() == [2, 2, 2, 2]
    wall = band(pd.concat([a, b]), "eval_pole_stable", x="wall_s", grid=5)
    assert len(wall) == 5


@pytest.mark.slow
def test_figures_and_report_from_synthetic_runs(tmp_path):
    rows = make_sweep(tmp_path)
    out = tmp_path / "report"
    path = write_report(tmp_path, out, QUICK, measure_cost=False, log=lambda *_: None)
    text = path.read_text()
    for png in ("speed", "knockouts", "capacity", "coupled_sweep", "coupled_best"):
        assert (out / "figures" / f"{png}.png").stat().st_size > 5000
        assert f"figures/{png}.png" in text
    assert "**quick**" in text and "Read with care" in text
    assert "| claim | thesis | ours | reproduced? | p (exact rank test) | verdict |" in text
    assert text.index("## Verdict rules") < text.index("## The thesis's numbers and ours")
    assert "(1 vs 1 seeds)" in text and "Open: fewer than 5 seeds per arm" in text
    assert (out / "results.csv").is_file() and (out / "curves.csv.gz").is_file()
    # augmented reached, naive did not: a censored ratio, same direction, but one seed: open
    assert "same direction" in text
    _, curves = build_tables(tmp_path, rows, QUICK, write=False)
    assert figures.fig_speed(curves, tmp_path / "x.png").is_file()


def test_report_only_does_not_replace_a_report_with_an_empty_one(tmp_path, capsys):
    from reports.__main__ import main

    out = tmp_path / "out"
    out.mkdir()
    (out / "REPORT.md").write_text("the committed report\n")
    rc = main(["report", "--budget", "quick", "--sweep-dir", str(tmp_path / "sweep"),
               "--out", str(out), "--no-cost"])
    assert rc == 2 and "no finished trial" in capsys.readouterr().err
    assert (out / "REPORT.md").read_text() == "the committed report\n"


def test_a_failed_export_leaves_its_cost_columns_empty_not_the_report(tmp_path, monkeypatch):
    from export.network import ExportError
    from reports import cost

    runs = {}
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "actor.pt").write_bytes(b"")
        runs[name] = str(tmp_path / name)

    def fake_run_cost(run_dir, out_dir, measure):
        if measure and run_dir.name == "b":
            raise ExportError("arm-none-eabi-gcc... failed: policy.c: error")
        return {"params": 1, "m4f_flash_bytes": 10} if measure else {"params": 1}

    monkeypatch.setattr(cost, "run_cost", fake_run_cost)
    monkeypatch.setattr(cost, "arm_available", lambda: True)
    results = pd.DataFrame([dict(experiment="capacity", status="done", config=f"cfg {n}", seed=0,
                                 run_dir=d) for n, d in runs.items()])
    costs, note = cost.capacity_costs(results, tmp_path, True, log=lambda *_: None)
    assert costs == {"cfg a": {"params": 1, "m4f_flash_bytes": 10}, "cfg b": {"params": 1}}
    assert "export failed for cfg b (arm-none-eabi-gcc... failed" in note


def test_report_rebuilds_from_its_committed_tables(tmp_path, capsys):
    """A fresh checkout has the tables but no trial folders: --from-tables rebuilds the report
    (rules, verdicts, plateau) from them and keeps the cost columns of capacity.csv."""
    from reports.__main__ import main

    rows = make_sweep(tmp_path / "sweep")
    out = tmp_path / "out"
    write_report(tmp_path / "sweep", out, QUICK, measure_cost=False, log=lambda *_: None)
    cap = pd.read_csv(out / "capacity.csv")
    cap["m4f_flash_bytes"] = 4242
    cap.to_csv(out / "capacity.csv", index=False)
    rc = main(["report", "--budget", "quick", "--sweep-dir", str(tmp_path / "gone"),
               "--out", str(out), "--from-tables"])
    assert rc == 0, capsys.readouterr().err
    text = (out / "REPORT.md").read_text()
    assert "--from-tables" in text and "## Verdict rules" in text and "| 4242 |" in text
    assert len(pd.read_csv(out / "results.csv")) == len(rows)
    (out / "report.json").unlink()
    assert main(["report", "--budget", "quick", "--out", str(out), "--from-tables"]) == 2
