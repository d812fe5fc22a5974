"""What a run records so that its figures mean what they say: a fresh seed per evaluation
(in metrics.csv) and the augmentation scale reading (in config.json and the actor file)."""
import csv
import json

import pandas as pd

from common.actor_file import load_actor
from tests.training.test_run import tiny
from training.run import DECIDE, FINAL, METRIC_FIELDS, SCREEN, Trainer


def test_every_evaluation_has_its_own_seed_in_metrics_csv(tmp_path):
    """6 iterations, evaluated at 2, 4, 6: three different seeds, none of them the base seed."""
    Trainer(tiny(tmp_path, max_env_steps=6 * 128, scale_reading="swapped")).run()
    df = pd.read_csv(tmp_path / "tiny" / "metrics.csv")
    seeds = df["eval_seed"].dropna().astype(int).tolist()
    assert df.loc[df["eval_seed"].notna(), "iteration"].tolist() == [2, 4, 6]
    assert len(set(seeds)) == 3 and 12345 not in seeds
    _, meta = load_actor(tmp_path / "tiny" / "actor.pt")
    assert meta["scale_reading"] == "swapped"
    assert json.loads((tmp_path / "tiny" / "config.json").read_text())["scale_reading"] == "swapped"


def test_seeds_differ_by_purpose_and_run_and_give_other_initial_states(tmp_path):
    """The deciding evaluation does not replay the screen's states (its first 200 would be the
    same under one seed); another training seed gets other evaluation states too."""
    from plants.batch_env import BatchedTask
    from plants.systems import get_system

    a, b = Trainer(tiny(tmp_path)), Trainer(tiny(tmp_path, seed=1))
    seeds = {a.eval_seed(10, SCREEN), a.eval_seed(10, DECIDE), a.eval_seed(10, FINAL),
             a.eval_seed(20, SCREEN), b.eval_seed(10, SCREEN)}
    assert len(seeds) == 5
    assert a.eval_seed(10, SCREEN) == Trainer(tiny(tmp_path)).eval_seed(10, SCREEN)  # deterministic
    system = get_system("cartpole")
    s1 = BatchedTask(system, 4, seed=a.eval_seed(10, SCREEN)).sample_initial_state(4)
    s2 = BatchedTask(system, 4, seed=a.eval_seed(10, DECIDE)).sample_initial_state(4)
    assert abs(s1 - s2).min() > 0


def test_resume_upgrades_a_metrics_file_without_the_seed_column(tmp_path):
    """A run from before eval_seed was recorded resumes with one consistent header."""
    Trainer(tiny(tmp_path, max_env_steps=2 * 128)).run()
    path = tmp_path / "tiny" / "metrics.csv"
    rows = list(csv.DictReader(open(path, newline="")))
    old = [f for f in METRIC_FIELDS if f != "eval_seed"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=old, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run()
    df = pd.read_csv(path)
    assert list(df.columns) == METRIC_FIELDS and df["iteration"].tolist() == [1, 2, 3, 4]
    assert df["eval_seed"].notna().tolist() == [False, False, False, True]


def test_a_quadruped_run_records_the_apex_slope_and_resume_adds_its_column(tmp_path):
    """Evaluations write eval_apex_slope (the system's summary metric); a run from before it
    was recorded resumes with the column added and its rows aligned."""
    from plants.systems import get_system
    from training.checkpoint import metric_fields

    quad = get_system("quadruped")
    kw = dict(system="quadruped", augmentation_group="none", actor_hidden=(8,),
              critic_hidden=(8,), episode_seconds=0.2, eval_episodes=4, screen_episodes=4)
    Trainer(tiny(tmp_path, max_env_steps=2 * 128, **kw)).run()
    path = tmp_path / "tiny" / "metrics.csv"
    full = metric_fields(quad.success_metrics, quad.error_metrics, quad.summary_metrics)
    assert next(csv.reader(open(path, newline=""))) == full
    rows = list(csv.DictReader(open(path, newline="")))
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[c for c in full if c != "eval_apex_slope"],
                           extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True, **kw)).run()
    df = pd.read_csv(path)
    assert "eval_apex_slope" in df.columns and df["iteration"].tolist() == [1, 2, 3, 4]
    assert df["eval_episodes"].dropna().tolist() == [4, 4]
    assert df["eval_accurate_jump"].dropna().between(0, 1).all()
