"""make bench-quadruped (reports/quadruped_bench.py): issue 23's targets, OK / MISSED / open, from
the saved actor.pt's own fresh evaluation."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from common.targets import QUADRUPED
from reports import quadruped_bench as QB
from reports.quadruped_eval import FreshEval


def fresh(rate: float, err: float = 0.02, slope: float = 1.0, n: int = 256) -> FreshEval:
    z = np.linspace(0.5, 0.9, n)
    hit = np.arange(n) < round(rate * n)
    return FreshEval(pd.DataFrame({"z_cmd": z, "apex_z": 0.7 + slope * (z - 0.7) + err,
                                   "apex_error": np.full(n, err), "accurate_jump": hit,
                                   "terminated": np.zeros(n, bool)}), 12345)


def info(tmp_path, group="both", seed=0, finished=True, steps=10_002_432, wall=2716.0):
    run = tmp_path / f"{group}-s{seed}"
    run.mkdir(exist_ok=True)
    (run / "config.json").write_text(json.dumps({"n_envs": 512, "n_steps": 24}))
    return {"run": run, "group": group, "seed": seed, "finished": finished, "env_steps": steps,
            "wall_s": wall, "max_env_steps": 10_000_000, "system": "quadruped", "sweep": False}


def status(lines):
    return {ln.text.split(" ")[0] + " " + ln.text.split(" ")[1]: ln.status for ln in lines}


def test_every_target_met(tmp_path):
    chosen = {("both", s): info(tmp_path, seed=s) for s in range(5)}
    evals = {k: fresh(0.95) for k in chosen}
    lines = QB.judge(chosen, evals)
    assert [ln.status for ln in lines] == ["OK"] * 7, [ln.text for ln in lines]


def test_each_miss_is_named(tmp_path):
    chosen = {("both", s): info(tmp_path, seed=s, wall=4000.0 if s == 0 else 100.0)
              for s in range(5)}
    evals = {("both", 0): fresh(0.85, err=0.042, slope=0.7), **{("both", s): fresh(0.92)
                                                                 for s in range(1, 4)},
             ("both", 4): fresh(0.75)}
    st = status(QB.judge(chosen, evals))
    assert st == {"accurate jump": "MISSED", "median apex": "MISSED", "apex-vs-command slope": "MISSED",
                  "env steps": "OK", "training wall-clock": "MISSED", "median augmented": "OK",
                  "worst augmented": "MISSED"}


def test_env_steps_past_the_budget_by_more_than_an_iteration_is_missed(tmp_path):
    chosen = {("both", 0): info(tmp_path, steps=10_002_432 + 12_288)}
    st = status(QB.judge(chosen, {("both", 0): fresh(0.95)}))
    assert st["env steps"] == "MISSED" and st["accurate jump"] == "OK"


def test_unfinished_or_missing_runs_and_few_seeds_are_open(tmp_path):
    assert {ln.status for ln in QB.judge({}, {})} == {"open"}
    chosen = {("both", 0): info(tmp_path, finished=False, steps=3_000_000),
              ("both", 1): info(tmp_path, seed=1), ("none", 0): info(tmp_path, "none")}
    lines = QB.judge(chosen, {k: fresh(0.99) for k in chosen})
    assert {ln.status for ln in lines} == {"open"}
    assert "still training (3,000,000 of 10,000,000 env steps)" in lines[0].text
    assert "1 finished augmented seed(s) of 5" in lines[-1].text


def test_targets_live_in_common_targets():
    assert (QUADRUPED.accurate_jump_min, QUADRUPED.apex_error_median_max, QUADRUPED.slope_range,
            QUADRUPED.max_env_steps, QUADRUPED.max_wall_s, QUADRUPED.eval_episodes,
            QUADRUPED.seeds_per_arm, QUADRUPED.median_augmented_min,
            QUADRUPED.worst_augmented_min) == (0.9, 0.03, (0.9, 1.1), 10_000_000, 3600.0, 256,
                                                5, 0.9, 0.8)


@pytest.fixture(scope="module")
def untrained_runs(tmp_path_factory):
    """Two finished-looking runs of untrained seeded actors (1 s episodes to keep it short)
    whose metrics.csv claims 100%: the bench must not believe it."""
    from training.untrained_run import make_actor_run

    root = tmp_path_factory.mktemp("qbench")
    runs = []
    for name, preset, group in (("quadruped-aug-s0", "quadruped-aug", "both"),
                                ("quadruped-naive-s0", "quadruped-naive", "none")):
        run = make_actor_run(root / "runs" / name, "quadruped", preset, group=group)
        cfg = json.loads((run / "config.json").read_text())
        cfg["episode_seconds"] = 1.0
        (run / "config.json").write_text(json.dumps(cfg))
        (run / "checkpoint.json").write_text(json.dumps({"env_steps": 10_002_432,
                                                         "wall_s": 2000.0}))
        (run / "metrics.csv").write_text("iteration,env_steps,wall_s,eval_accurate_jump\n"
                                         "814,10002432,2000,1.0\n")
        runs.append(run)
    return root, runs


def short_episode_presets(monkeypatch):
    """The presets as the fixture's runs were made (1 s episodes), so they are the recipe's."""
    from training.presets import PRESETS

    for name in ("quadruped-aug", "quadruped-naive"):
        monkeypatch.setitem(PRESETS, name, {**PRESETS[name], "episode_seconds": 1.0})


def test_the_bench_evaluates_the_saved_policy_and_fails_on_a_miss(untrained_runs, capsys,
                                                                  monkeypatch):
    root, runs = untrained_runs
    monkeypatch.chdir(root)
    short_episode_presets(monkeypatch)
    assert QB.main(["--episodes", "256"]) == 1
    out = capsys.readouterr()
    assert "runs/quadruped-aug-s0 (finished, 10,002,432 env steps" in out.out
    assert "runs/quadruped-naive-s0" in out.out
    assert "MISSED accurate jump" in out.out and "open   median augmented" in out.out
    assert "verdict: Final accurate jump, augmented (both) vs naive" in out.out
    assert "target(s) missed" in out.err


def test_a_run_of_another_recipe_is_named_and_not_read(untrained_runs, monkeypatch):
    """A config field off the arm's preset, or a checkpoint of another task: not the recipe's
    seed 0 (a run from before a recipe change must not stand for it)."""
    from training.presets import PRESETS

    root, runs = untrained_runs
    short_episode_presets(monkeypatch)
    assert QB.pick(runs)[0].keys() == {("both", 0), ("none", 0)}
    monkeypatch.setitem(PRESETS, "quadruped-aug", {**PRESETS["quadruped-aug"], "ent_coef": 0.005})
    chosen, notes = QB.pick(runs)
    assert chosen.keys() == {("none", 0)}
    assert any("another recipe" in n and "ent_coef 0.01, the preset's 0.005" in n for n in notes)
    monkeypatch.undo()
    short_episode_presets(monkeypatch)
    monkeypatch.setattr("training.checkpoint.checkpoint_state",
                        lambda run: {"task_digest": "0123456789abcdef"})
    chosen, notes = QB.pick(runs)
    assert chosen == {} and all("task digest 0123456789abcdef, today's" in n for n in notes)


def test_a_sweep_trial_is_read_from_the_reports_evaluation(untrained_runs, tmp_path, capsys,
                                                           monkeypatch):
    """The report evaluated the trial's actor.pt on the same fresh episodes (its cache in
    <sweep>/evals/): the bench prints those figures and does not run them again; a new actor.pt
    is evaluated afresh."""
    import shutil

    from reports import quadruped_eval as QE

    _, runs = untrained_runs
    trial = tmp_path / "runs" / "sweeps" / "quadruped-local" / "trials" / "both-2x64-tbudget-s0"
    shutil.copytree(runs[0], trial)
    short_episode_presets(monkeypatch)
    ev = QE.cached_evaluation(trial, trial.parent.parent / "evals", trial.name, 256)

    calls = []
    monkeypatch.setattr(QE, "evaluate_run", lambda *a, **k: calls.append(a) or ev)
    QB.main([str(trial)])
    assert f"accurate jump {ev.accurate_jump * 100:.1f}%" in capsys.readouterr().out
    assert calls == []
    (trial / "actor.pt").write_bytes((trial / "actor.pt").read_bytes() + b"\0")
    QB.main([str(trial)])
    assert len(calls) == 1


def test_no_runs_is_exit_2(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert QB.main([]) == 2
    assert "no quadruped runs found" in capsys.readouterr().err


def test_precision_prints_both_errors_per_arm_as_medians_over_seeds():
    """The highest apex (the target's) and the typical jump, medians over each arm's seeds."""
    def ev(highest, typical):
        e = fresh(1.0, err=highest)
        e.episodes["jump_z"] = e.episodes["z_cmd"] - typical
        e.episodes["jump_error"] = typical
        return e

    evals = {("both", 0): ev(0.04, 0.02), ("both", 1): ev(0.02, 0.03), ("both", 2): ev(0.01, 0.05),
             ("none", 0): ev(0.05, 0.01)}
    assert QB.precision(evals) == ("precision (medians over seeds): augmented 2.0 cm highest "
                                   "apex, 3.0 cm typical jump (3 seeds); naive 5.0 cm highest "
                                   "apex, 1.0 cm typical jump (1 seeds)")
    assert evals[("both", 0)].jump_slope == pytest.approx(1.0)
