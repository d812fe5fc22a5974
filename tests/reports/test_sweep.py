"""The sweep runner: finished trials are skipped and the table rebuilt, interrupted ones resume
from their checkpoint, a changed config is refused; and one real quick sweep on local Ray."""
import dataclasses
import json

import pandas as pd
import pytest

from reports import sweep
from reports.experiments import BUDGETS, plan, unique_trials
from reports.sweep import (SweepError, budget_change, prepare, run_sweep, trial_config,
                           trial_states)
from tests.reports.synthetic import write_trial

QUICK = BUDGETS["quick"]


def finish_all(sweep_dir, keys=("speed",)):
    rows = plan(QUICK, keys)
    states = trial_states(QUICK, rows, sweep_dir)
    for st in states.values():
        write_trial(st.run_dir, [0.2, 0.97])
        (st.run_dir / "trial.json").write_text(st.trial_json)
    return rows


def test_finished_trials_are_skipped_and_the_table_rebuilt(tmp_path, monkeypatch):
    finish_all(tmp_path)
    (tmp_path / "results.csv").write_text("stale\n")
    monkeypatch.setattr(sweep, "connect", lambda *a, **k: pytest.fail("Ray started for nothing"))
    s = run_sweep(QUICK, ("speed",), tmp_path, progress=False)
    assert s.ran == [] and len(s.skipped) == 2
    df = pd.read_csv(tmp_path / "results.csv")
    assert len(df) == 2 and set(df["steps_to_95"]) == {2000}
    assert json.loads((tmp_path / "plan.json").read_text())["budget"]["name"] == "quick"


def test_changed_config_is_refused_then_rerun_moves_it_aside(tmp_path, monkeypatch):
    finish_all(tmp_path)
    st = next(iter(trial_states(QUICK, plan(QUICK, ("speed",)), tmp_path).values()))
    tj = json.loads(st.trial_json)
    tj["config"]["learning_rate"] = 1.0
    (st.run_dir / "trial.json").write_text(json.dumps(tj))
    with pytest.raises(SweepError, match="learning_rate"):
        run_sweep(QUICK, ("speed",), tmp_path, progress=False)


    def fake_connect(*a, **k):
        raise RuntimeError("stop here")  # we only check the folder was moved before training

    monkeypatch.setattr(sweep, "connect", fake_connect)
    with pytest.raises(RuntimeError, match="stop here"):
        run_sweep(QUICK, ("speed",), tmp_path, progress=False, on_change="rerun")
    assert not st.run_dir.exists() and list(st.run_dir.parent.glob(st.run_dir.name + ".stale-*"))



def test_a_finished_trial_from_before_a_config_field_existed_stays_done(tmp_path):
    """Its trial.json lacks a field TrainConfig gained since (at its default today): done, not
    'changed' (which would refuse the sweep with no field to name)."""
    finish_all(tmp_path)
    for st in trial_states(QUICK, plan(QUICK, ("speed",)), tmp_path).values():
        tj = json.loads(st.trial_json)
        del tj["config"]["desired_kl_final"], tj["config"]["kl_anneal_start"]
        (st.run_dir / "trial.json").write_text(json.dumps(tj))
    states = trial_states(QUICK, plan(QUICK, ("speed",)), tmp_path)
    assert {s.status for s in states.values()} == {"done"}


def test_a_finished_trial_saved_with_the_episode_length_spelled_out_stays_done(tmp_path):
    """Before the quadruped, TrainConfig's episode_seconds was 10.0; now None means the system's
    default (the cartpole's 10 s). A trial saved then is the trial planned today; another
    length is not."""
    b = dataclasses.replace(QUICK, trainer={k: v for k, v in QUICK.trainer.items()
                                            if k != "episode_seconds"})
    rows = plan(b, ("speed",))
    states = trial_states(b, rows, tmp_path)
    assert {json.loads(st.trial_json)["config"]["episode_seconds"] for st in states.values()} == {10.0}
    for length, expect in ((10.0, "done"), (None, "done"), (5.0, "changed")):
        for st in states.values():
            write_trial(st.run_dir, [0.2, 0.97])
            tj = json.loads(st.trial_json)
            tj["config"]["episode_seconds"] = length
            (st.run_dir / "trial.json").write_text(json.dumps(tj))
        assert {s.status for s in trial_states(b, rows, tmp_path).values()} == {expect}, length


def test_a_trial_of_another_task_is_refused(tmp_path, monkeypatch):
    """A constant of the plant changed since the trials ran (their configs are the same): the
    sweep refuses them, naming the task; a trial.json from before the digest was kept (no
    "task") counts as today's task."""
    import plants.systems.cartpole as cartpole

    finish_all(tmp_path)
    monkeypatch.setattr(sweep, "connect", lambda *a, **k: pytest.fail("Ray started for nothing"))
    states = trial_states(QUICK, plan(QUICK, ("speed",)), tmp_path)
    assert {s.status for s in states.values()} == {"done"}
    first = next(iter(states.values()))
    assert json.loads(first.trial_json)["task"] == sweep.budget_task_digest(QUICK)
    legacy = json.loads(first.trial_json)
    del legacy["task"]
    (first.run_dir / "trial.json").write_text(json.dumps(legacy))
    assert trial_states(QUICK, plan(QUICK, ("speed",)), tmp_path)[first.trial.name].status == "done"

    monkeypatch.setattr(cartpole, "FORCE_LIMIT", cartpole.FORCE_LIMIT * 2)
    with pytest.raises(SweepError, match="the task \\(digest"):
        run_sweep(QUICK, ("speed",), tmp_path, progress=False)


def test_a_new_budget_keeps_extends_or_refuses():
    old = {"lr": 1.0, "max_env_steps": 1000}
    reached = {"reached_target": True, "env_steps": 800}
    capped = {"reached_target": False, "env_steps": 1000}
    assert budget_change(old, {"lr": 2.0, "max_env_steps": 1000}, reached) == "changed"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 2000}, reached) == "kept"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 800}, reached) == "kept"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 500}, reached) == "changed"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 2000}, capped) == "extend"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 500}, capped) == "changed"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 2000}, None) == "todo"
    assert budget_change(old, {"lr": 1.0, "max_env_steps": 500}, None) == "changed"


def test_trials_planned_by_two_experiments_get_the_larger_budget():
    b = dataclasses.replace(QUICK, experiment_steps={"knockouts": 999})
    rows = plan(b, ("speed", "knockouts"))
    shared = [t for t in unique_trials(rows) if t.config.label.startswith("both")]
    assert len(shared) == 1 and shared[0].max_env_steps == 999
    assert trial_config(shared[0], b, "/tmp").max_env_steps == 999


def test_knockouts_reuse_every_learning_speed_seed():
    local = BUDGETS["local"]
    b = dataclasses.replace(local, seeds={**local.seeds, "knockouts": 2})
    rows = plan(b, ("speed", "knockouts"))
    seeds = lambda cfg: sorted(r.trial.seed for r in rows  # noqa: E731
                               if r.experiment == "knockouts" and r.config == cfg)
    assert seeds("both groups") == seeds("none (naive)") == [0, 1, 2, 3, 4]
    assert seeds("dynamics only") == [0, 1]
    assert len(plan(b, ("knockouts",))) == 4 * 2


def test_trials_run_seed_by_seed(tmp_path):
    """A sweep stopped part way has every arm at the same seeds: seed 0 of every config runs
    before any seed 1, and a finished trial is not run again."""
    from reports.experiments import QUADRUPED_BUDGETS

    b = QUADRUPED_BUDGETS["local"]
    rows = plan(b, ("knockouts",))
    states = sweep.trial_states(b, rows, tmp_path)
    states["both-2x64-tbudget-s0"].status = "done"
    order = [(s.trial.seed, s.trial.config.label) for s in sweep.run_order(states)]
    assert [seed for seed, _ in order] == sorted(seed for seed, _ in order)
    assert order[:4] == [(0, "kinematics-2x64-tbudget"), (0, "contact-2x64-tbudget"),
                         (0, "none-2x64-tbudget"), (1, "both-2x64-tbudget")]
    assert len(order) == 4 * 5 - 1


def test_local_budget_has_five_seeds_for_every_two_arm_claim():
    """Issue 15: >= 5 seeds per arm for the A/B, knockouts, scale readings, architecture control
    and coupled rewards; the scale experiment's spec rows are the knockout trials themselves."""
    local = BUDGETS["local"]
    rows = plan(local)
    per = {}
    for r in rows:
        per.setdefault((r.experiment, r.config), set()).add(r.trial.seed)
    for (exp, cfg), seeds in per.items():
        if exp != "capacity":
            assert len(seeds) >= 5, (exp, cfg)
    names = lambda exp: {r.trial.name for r in rows if r.experiment == exp}  # noqa: E731
    spec = {n for n in names("scale") if "swapped" not in n}
    full = {n for n in spec if "-2x64-" in n}
    assert full and full <= names("knockouts")  # the spec rows are the knockout trials
    assert spec - full == {f"both-1x14-t95-s{s}" for s in range(5)}  # and train-min's actor
    assert "both-1x14-t95-s0" in names("capacity")
    assert {n for n in names("scale") if "swapped" in n} and not names("scale") & names("coupled")
    arch_trials = names("architecture")
    assert "none-3x32-t95-s0" in arch_trials & names("capacity")  # one trial, the larger budget
    assert [t.max_env_steps for t in unique_trials(rows) if t.name == "none-3x32-t95-s0"] == [
        local.env_steps("architecture")]


def _checkpoint(d, steps, steps_to_target):
    """A model.zip as far as the sweep reads it: SB3's ``data`` with the trainer's bookkeeping."""
    import zipfile

    from training.checkpoint import CHECKPOINT_ATTR

    with zipfile.ZipFile(d / "model.zip", "w") as z:
        z.writestr("data", json.dumps({"num_timesteps": steps, CHECKPOINT_ATTR: {
            "wall_s": 4.0, "steps_to_target": steps_to_target, "wall_to_target": None}}))


def test_prepare_resumes_from_a_checkpoint(tmp_path):
    """(The Trainer drops the metrics rows past the checkpoint: tests/training/test_run.py.)"""
    t = unique_trials(plan(QUICK, ("speed",)))[0]
    cfg = trial_config(t, QUICK, tmp_path)
    d = cfg.run_dir
    write_trial(d, [0.1, 0.2, 0.3, 0.4])
    (d / "result.json").unlink()
    (d / "config.json").write_text(cfg.to_json())
    _checkpoint(d, 2000, None)
    new, resumed = prepare(cfg)
    assert resumed and new.resume and new.max_env_steps == cfg.max_env_steps
    # reached the target before it was cut off: evaluate only, train no further
    _checkpoint(d, 2000, 2000)
    new, _ = prepare(cfg)
    assert new.max_env_steps == 2000


def test_prepare_starts_afresh_without_a_checkpoint(tmp_path):
    cfg = trial_config(unique_trials(plan(QUICK, ("speed",)))[0], QUICK, tmp_path)
    cfg.run_dir.mkdir(parents=True)
    (cfg.run_dir / "config.json").write_text(cfg.to_json())
    new, resumed = prepare(cfg)
    assert not resumed and not cfg.run_dir.exists()


def test_prepare_removes_only_what_a_trial_wrote(tmp_path):
    """Issue 20 item 2: starting a trial afresh deletes the run's own files, never others."""
    cfg = trial_config(unique_trials(plan(QUICK, ("speed",)))[0], QUICK, tmp_path)
    cfg.run_dir.mkdir(parents=True)
    (cfg.run_dir / "config.json").write_text(cfg.to_json())
    (cfg.run_dir / "metrics.csv").write_text("iteration\n")
    (cfg.run_dir / "notes.md").write_text("mine")
    prepare(cfg)
    assert sorted(p.name for p in cfg.run_dir.iterdir()) == ["notes.md"]


@pytest.mark.timeout(1800)  # a hang guard, not a speed test: CI may share the cores
@pytest.mark.slow
def test_quick_sweep_on_local_ray(tmp_path, ray_cleanup):
    """Two tiny trials on local Ray (2 CPUs), the table, then a re-run that skips both and a
    resumed trial after its marker is removed. The first sweep starts and stops its own Ray;
    the later ones share one (started as the sweep starts it), which keeps the test short."""
    import ray

    from reports.report import write_report

    s = run_sweep(QUICK, ("speed",), tmp_path, max_concurrent=2, progress=False)
    assert sorted(s.ran) == sorted(t.trial.name for t in s.states.values()) and not s.errors
    assert not ray.is_initialized()  # the sweep shut down the Ray it started
    sweep.start_local_ray(2)
    df = pd.read_csv(tmp_path / "results.csv")
    assert len(df) == 2 and (df["status"] == "done").all() and (df["env_steps"] == 384).all()
    curves = pd.read_csv(tmp_path / "curves.csv")
    assert sorted(curves.groupby("trial")["iteration"].max()) == [3, 3]
    again = run_sweep(QUICK, ("speed",), tmp_path, progress=False)
    assert again.ran == [] and len(again.skipped) == 2
    # an interrupted trial (no marker, a checkpoint): resumed, not retrained from scratch
    d = next(iter(s.states.values())).run_dir
    (d / "result.json").unlink()
    third = run_sweep(QUICK, ("speed",), tmp_path, progress=False)
    assert third.ran == [d.name]
    assert json.loads((d / "result.json").read_text())["resumed"] is True
    assert pd.read_csv(d / "metrics.csv")["iteration"].tolist() == [1, 2, 3]
    # a larger budget: both trials (capped, target not reached) continue from their checkpoints
    bigger = dataclasses.replace(QUICK, max_env_steps=5 * 16 * 8)
    fourth = run_sweep(bigger, ("speed",), tmp_path, progress=False)
    assert sorted(fourth.ran) == sorted(s.ran) and not fourth.errors
    assert json.loads((d / "trial.json").read_text())["extended_from"] == 384
    assert (d / "result.to-384.json").is_file()
    assert pd.read_csv(d / "metrics.csv")["iteration"].tolist() == [1, 2, 3, 4, 5]
    assert json.loads((d / "result.json").read_text())["env_steps"] == 640
    # extended again: trial.json still names the budget it first ran to
    run_sweep(dataclasses.replace(QUICK, max_env_steps=6 * 16 * 8), ("speed",), tmp_path,
              progress=False)
    assert json.loads((d / "trial.json").read_text())["extended_from"] == 384
    assert json.loads((d / "result.json").read_text())["env_steps"] == 768
    path = write_report(tmp_path, tmp_path / "report", QUICK, keys=("speed",), measure_cost=False,
                        log=lambda *_: None)
    assert "augmented (both)" in path.read_text()


def test_progress_view_shows_running_and_finished_trials(tmp_path):
    from rich.console import Console

    from reports.sweep import ProgressView

    rows = finish_all(tmp_path)
    states = trial_states(QUICK, rows, tmp_path)
    running, done = list(states.values())
    running.status = "running"
    view = ProgressView(states, enabled=False)
    view.finished(done)
    console = Console(record=True, width=120)
    console.print(view._render())
    text = console.export_text()
    assert "trials 1/2" in text and running.trial.name in text and "97.0%" in text
    assert "reached" in text


def test_a_trial_saved_before_a_config_field_existed_is_not_changed():
    """A trial's config.json from before ``learning_rate_max`` existed (and naming the preset
    it ran under) compares equal to today's config with the field at its default."""
    from reports.sweep import budget_change, identity, with_defaults
    from training.config import TrainConfig

    new = identity(TrainConfig(critic_hidden=(128, 128)))
    old = dict(new, preset="train-min")
    old.pop("learning_rate_max")
    assert budget_change(with_defaults(old), new, None) == "todo"
    assert budget_change(with_defaults(dict(old, learning_rate_max=3e-2)), new, None) == "changed"
