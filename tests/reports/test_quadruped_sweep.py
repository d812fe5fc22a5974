"""The quadruped's experiments in the sweep machinery (issue 23, item 4): the plan, adopting runs
trained by hand, reports/quadruped/ from toy trials, and the verdict rules on its rates."""
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from reports import experiments as E
from reports import quadruped_report as QR
from reports import sweep
from training.presets import PRESETS, QUADRUPED_LOCAL_STEPS

LOCAL, QUICK = E.QUADRUPED_BUDGETS["local"], E.QUADRUPED_BUDGETS["quick"]


def test_local_plan_is_five_seeds_per_arm_and_per_knockout():
    """5 vs 5: the report's verdict rules leave a comparison with fewer seeds open."""
    trials = E.unique_trials(E.plan(LOCAL))
    by = {}
    for t in trials:
        by.setdefault(t.config.values["augmentation_group"], []).append(t.seed)
    assert by == {"both": [0, 1, 2, 3, 4], "none": [0, 1, 2, 3, 4], "kinematics": [0, 1, 2, 3, 4],
                  "contact": [0, 1, 2, 3, 4]}
    assert {t.max_env_steps for t in trials} == {QUADRUPED_LOCAL_STEPS}
    # the knockouts' augmented and naive rows are the jump trials, all of their seeds
    rows = [r for r in E.plan(LOCAL) if r.experiment == "knockouts"]
    assert sum(r.trial.config.values["augmentation_group"] == "none" for r in rows) == 5


@pytest.mark.parametrize("group,preset", [("both", "quadruped-aug"), ("none", "quadruped-naive"),
                                          ("kinematics", "quadruped-aug")])
def test_a_trial_is_the_preset_with_only_its_group_changed(tmp_path, group, preset):
    t = next(t for t in E.unique_trials(E.plan(LOCAL))
             if t.config.values["augmentation_group"] == group and t.seed == 1)
    got = sweep.identity(sweep.trial_config(t, LOCAL, tmp_path))
    from training.config import TrainConfig

    want = sweep.identity(TrainConfig(**{**PRESETS[preset], "augmentation_group": group,
                                         "seed": 1, "name": t.name}))
    assert got == want


def test_the_cartpole_plan_is_unchanged():
    rows = E.plan(E.BUDGETS["local"])
    assert (len(rows), len(E.unique_trials(rows))) == (106, 79)
    assert E.plan(E.BUDGETS["local"], E.EXPERIMENT_KEYS) == rows


def test_the_cli_plans_the_quadruped(capsys):
    from reports.__main__ import main

    assert main(["plan", "--system", "quadruped", "--budget", "local"]) == 0
    out = capsys.readouterr().out
    assert "20 distinct trials of 10,000,000 env steps" in out and "contact-2x64-tbudget-s4" in out
    with pytest.raises(SystemExit) as e:
        main(["plan", "--system", "quadruped", "--experiments", "speed"])
    assert e.value.code == 2


def _hand_run(tmp_path, preset="quadruped-naive", seed=0, **change):
    """A run trained by hand (python -m training --preset ...) at the quick budget's toy size."""
    from training.config import TrainConfig
    from training.run import Trainer

    cfg = TrainConfig(**{**PRESETS[preset], **QUICK.trainer, "max_env_steps": QUICK.max_env_steps,
                         "seed": seed, "preset": preset, "name": f"{preset}-s{seed}",
                         "runs_dir": tmp_path / "runs", "progress": False,
                         "tensorboard": False, "torch_threads": 1, "sim_threads": 1, **change})
    Trainer(cfg.validate()).run()
    return tmp_path / "runs" / cfg.name


def _weights(run):
    from common.actor_file import load_actor

    mlp, _ = load_actor(run / "actor.pt")
    return [v.numpy().tobytes() for v in mlp.state_dict().values()]


def test_a_run_trained_by_hand_is_adopted_not_retrained(tmp_path):
    run = _hand_run(tmp_path)
    rows = E.plan(QUICK)
    sw = tmp_path / "sweep"
    (t, why), = sweep.match_runs(QUICK, rows, sw, [run]).values()
    assert t.name == "none-2x64-tbudget-s0", why
    before = _weights(run)
    assert sweep.adopt_runs(QUICK, rows, sw, [run]) == {t.name: f"adopted from {run}"}
    dest = sw / "trials" / t.name
    assert json.loads((dest / "adopted.json").read_text())["as"] == t.name
    st = sweep.trial_states(QUICK, rows, sw)[t.name]
    assert st.status == "todo"
    res = sweep.execute_trial(st.cfg_json, st.trial_json)
    # resumed at its budget: the final evaluation only, no step trained again
    assert res["resumed"] and res["env_steps"] == QUICK.max_env_steps
    assert _weights(dest) == before
    assert _weights(run) == before  # the hand-trained folder is untouched
    assert sweep.trial_states(QUICK, rows, sw)[t.name].status == "done"
    # adopting again keeps the sweep's own folder
    assert "kept" in sweep.adopt_runs(QUICK, rows, sw, [run])[t.name]


def test_a_run_with_another_recipe_is_refused_by_name(tmp_path):
    run = _hand_run(tmp_path, learning_rate=3e-4)
    with pytest.raises(sweep.SweepError, match=r"differs from none-2x64-tbudget-s0 in learning_rate"):
        sweep.adopt_runs(QUICK, E.plan(QUICK), tmp_path / "sweep", [run])
    assert not (tmp_path / "sweep" / "trials").exists()


def test_a_run_of_another_task_is_refused(tmp_path, monkeypatch):
    """Same config, but a plant constant changed since it trained: not the planned trial."""
    import plants.systems.quadruped as quadruped

    run = _hand_run(tmp_path)
    monkeypatch.setattr(quadruped, "W_APEX", quadruped.W_APEX * 2)
    with pytest.raises(sweep.SweepError, match=r"trained on another quadruped task \(task digest"):
        sweep.adopt_runs(QUICK, E.plan(QUICK), tmp_path / "sweep", [run])
    assert not (tmp_path / "sweep" / "trials").exists()


@pytest.fixture(scope="module")
def quick_sweep(tmp_path_factory):
    """The quick budget's 4 toy trials, in process (3 iterations each), and the report."""
    root = tmp_path_factory.mktemp("qsweep")
    sw, out = root / "sweep", root / "out"
    rows = E.plan(QUICK)
    sweep.write_plan(sw, QUICK, rows)
    for st in sweep.trial_states(QUICK, rows, sw).values():
        sweep.execute_trial(st.cfg_json, st.trial_json)
    path = QR.write_quadruped_report(sw, out, QUICK)
    return sw, out, path


def test_the_report_has_its_tables_figures_and_verdicts(quick_sweep):
    sw, out, path = quick_sweep
    text = path.read_text()
    for f in ("sweep-curves.png", "sweep-scatter.png", "results.csv", "curves.csv.gz", "episodes.csv.gz"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    res = pd.read_csv(out / "results.csv")
    assert set(res["trial"]) == {f"{g}-2x64-tbudget-s0" for g in E.QUADRUPED_GROUPS}
    assert (res["status"] == "done").all() and res["accurate_jump"].between(0, 1).all()
    assert (res["eval_episodes"] == QUICK.eval_episodes).all()
    ep = pd.read_csv(out / "episodes.csv.gz")
    assert len(ep) == 4 * QUICK.eval_episodes
    assert {"z_cmd", "apex_z", "apex_error", "accurate_jump", "terminated"} <= set(ep.columns)
    assert np.allclose(ep["apex_error"], (ep["apex_z"] - ep["z_cmd"]).abs(), equal_nan=True)
    # the report's rate is the fresh episodes' own
    both = res[res["group"] == "both"].iloc[0]
    assert both["accurate_jump"] == pytest.approx(ep[ep["group"] == "both"]["accurate_jump"].mean())
    cur = pd.read_csv(out / "curves.csv.gz")
    assert {"env_steps", "wall_s", "eval_accurate_jump", "eval_apex_error"} <= set(cur.columns)
    assert len(cur) >= 4 * 3
    assert text.count("| Final accurate jump, ") == 4
    assert "Open: fewer than 5 seeds per arm (1 vs 1)" in text
    assert "![scatter](sweep-scatter.png)" in text and "quadruped-quick" in text


def test_a_rebuilt_report_evaluates_nothing_again(quick_sweep, monkeypatch, tmp_path):
    sw, _, _ = quick_sweep
    import reports.quadruped_eval as QE

    def boom(*a, **k):
        raise AssertionError("evaluated again")

    monkeypatch.setattr(QE, "evaluate_run", boom)
    QR.write_quadruped_report(sw, tmp_path / "again", QUICK)
    assert (tmp_path / "again" / "REPORT.md").is_file()


def _results(rates: dict[str, list[float]]) -> pd.DataFrame:
    return pd.DataFrame([{"trial": f"{g}-s{i}", "group": g, "status": "done", "accurate_jump": r}
                         for g, rs in rates.items() for i, r in enumerate(rs)])


def test_verdicts_follow_the_seed_and_direction_rules():
    aug, naive = [0.9, 0.92, 0.95, 0.97, 0.99], [0.3, 0.4, 0.45, 0.5, 0.6]
    c = {x.claim: x for x in QR.compare(_results({"both": aug, "none": naive,
                                                  "kinematics": aug[:3], "contact": naive[:3]}))}
    head = c["Final accurate jump, augmented (both) vs naive"]
    assert head.reproduced is True and head.p_value == pytest.approx(2 / 252)
    assert head.verdict.startswith("Same direction")
    k = c["Final accurate jump, kinematics only vs naive"]
    assert k.reproduced is None and k.verdict.startswith("Open: fewer than 5 seeds per arm (3 vs 5)")
    rev = QR.compare(_results({"both": naive, "none": aug}))[0]
    assert rev.reproduced is False and "Opposite direction" in rev.verdict
    close = QR.compare(_results({"both": [0.5, 0.6, 0.72, 0.8, 0.9],
                                 "none": [0.55, 0.65, 0.7, 0.75, 0.85]}))[0]
    assert close.reproduced is None and close.verdict.startswith("Open: the arms do not differ")
    tie = QR.compare(_results({"both": naive, "none": naive}))[0]
    assert tie.reproduced is None and "Open: no difference" in tie.verdict
    missing = QR.compare(_results({"both": aug}))[0]
    assert missing.reproduced is None and "Not measured" in missing.verdict


def test_speed_and_precision_are_judged_with_fewer_and_lower_better():
    """Steps to 45% come from training's screens (never reached: slowest); apex errors from the
    fresh evaluations; both by the seed and direction rules."""
    fast, slow = [0.3e6, 0.3e6, 0.6e6, 0.6e6, 0.9e6], [1.2e6, 1.5e6, 1.5e6, 1.8e6, None]
    rows, curves = [], []
    for g, firsts, err in (("both", fast, 0.01), ("none", slow, 0.04)):
        for i, first in enumerate(firsts):
            t = f"{g}-s{i}"
            rows.append({"trial": t, "group": g, "status": "done", "accurate_jump": 0.9,
                         "apex_error_median": err + 0.001 * i, "jump_error_median": 0.03})
            for k in range(1, 8):  # a screen every 0.3M steps, at 0.6 from ``first`` on
                steps = 0.3e6 * k
                curves.append({"trial": t, "env_steps": steps,
                               "eval_accurate_jump": 0.6 if first and steps >= first else 0.2})
    c = {x.claim: x for x in QR.compare_speed_and_precision(pd.DataFrame(rows), pd.DataFrame(curves))}
    speed = c["Env steps to 45% accurate jump, augmented (both) vs naive"]
    assert speed.reproduced is True and speed.p_value == pytest.approx(2 / 252)
    assert "not reached" in speed.ours and "0.60M vs 1.50M, 2.50x" in speed.verdict
    apex = c["Final median apex error, augmented (both) vs naive"]
    assert apex.reproduced is True and "1.2 cm vs 4.2 cm" in apex.verdict
    typical = c["Final typical-jump error, augmented (both) vs naive"]
    assert typical.reproduced is None and "Open: no difference" in typical.verdict
    assert QR.steps_to_rate(pd.DataFrame(curves), "none-s4") == float("inf")
