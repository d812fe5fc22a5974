"""A run writes its artefacts, resumes from its checkpoint, and refuses corrupt ones clearly."""
import json

import pandas as pd
import pytest

from training.__main__ import main
from common.actor_file import load_actor
from training.config import TrainConfig
from training.run import RunError, Trainer

TINY = dict(n_envs=16, n_steps=8, n_minibatches=2, eval_every=2, eval_episodes=16, screen_episodes=16,
            checkpoint_every=1, target_success=None, progress=False, sim_threads=1,
            tensorboard=False, episode_seconds=0.5)


def tiny(tmp_path, **kw):
    return TrainConfig(runs_dir=tmp_path, **{"name": "tiny", **TINY, **kw})


def tiny_flags() -> list[str]:
    """The TINY config (but its target) as command-line flags."""
    return [a for k, v in TINY.items() if k != "target_success"
            for a in ((f"--{k.replace('_', '-')}" if v else f"--no-{k.replace('_', '-')}",)
                      if isinstance(v, bool) else (f"--{k.replace('_', '-')}", str(v)))]


def test_run_writes_config_checkpoints_metrics_and_plot(tmp_path):
    """3 iterations of 128 steps: config.json, model.zip, actor.pt, metrics.csv (one row per
    iteration, eval every 2), curve.png."""
    res = Trainer(tiny(tmp_path, max_env_steps=3 * 128)).run()
    d = tmp_path / "tiny"
    assert {"config.json", "model.zip", "actor.pt", "metrics.csv", "curve.png",
            "checkpoint.json"} <= {p.name for p in d.iterdir()}
    assert TrainConfig.from_json((d / "config.json").read_text()).n_envs == 16
    df = pd.read_csv(d / "metrics.csv")
    assert df["iteration"].tolist() == [1, 2, 3]
    assert df["eval_pole_stable"].notna().tolist() == [False, True, False]
    mlp, meta = load_actor(d / "actor.pt")
    assert meta["sizes"] == [10, 14, 1] and meta["augmentation_group"] == "both"
    assert res.env_steps == 384


@pytest.mark.slow
def test_resume_continues_from_the_checkpoint(tmp_path):
    """A resumed run starts at the saved step count and appends to metrics.csv."""
    Trainer(tiny(tmp_path, max_env_steps=2 * 128)).run()
    res = Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run()
    assert res.env_steps == 4 * 128
    df = pd.read_csv(tmp_path / "tiny" / "metrics.csv")
    assert df["iteration"].tolist() == [1, 2, 3, 4]
    assert json.loads((tmp_path / "tiny" / "checkpoint.json").read_text())["env_steps"] == 512


def test_the_annealed_kl_target_reaches_the_last_update(tmp_path, monkeypatch):
    """Each update trains toward the target of its step count: flat to kl_anneal_start of the
    budget, then falling to desired_kl_final."""
    from training.ppo import AdaptivePPO

    seen = []
    train = AdaptivePPO.train
    monkeypatch.setattr(AdaptivePPO, "train", lambda self: (seen.append(self.desired_kl), train(self))[1])
    Trainer(tiny(tmp_path, max_env_steps=4 * 128, desired_kl_final=0.002, kl_anneal_start=0.5)).run()
    assert seen == pytest.approx([0.01, 0.01, 0.006, 0.002])


def test_existing_run_is_not_overwritten(tmp_path):
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    with pytest.raises(RunError, match="already exists: pass --resume"):
        Trainer(tiny(tmp_path, max_env_steps=128)).run()


def test_corrupt_checkpoint_gets_a_clear_error(tmp_path, capsys):
    """A truncated model.zip: one 'error: ... corrupt checkpoint' line and exit code 2."""
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    zpath = tmp_path / "tiny" / "model.zip"
    zpath.write_bytes(zpath.read_bytes()[:200])
    args = ["--runs-dir", str(tmp_path), "--name", "tiny", "--resume"]
    for k, v in TINY.items():
        flag = "--" + k.replace("_", "-")
        if isinstance(v, bool):
            args.append(flag if v else flag.replace("--", "--no-", 1))
        elif v is None:
            args += [flag, "None"]
        else:
            args += [flag, str(v)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "training: error:" in err and "corrupt checkpoint" in err and err.count("\n") == 1


def test_resume_refuses_a_different_architecture(tmp_path):
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    with pytest.raises(RunError, match="actor_hidden"):
        Trainer(tiny(tmp_path, max_env_steps=256, resume=True, actor_hidden=(32,))).run()


def test_resume_refuses_a_checkpoint_of_another_task(tmp_path, monkeypatch):
    """A constant of the system changed since the checkpoint (the config cannot see it): the
    resume is refused and names the task digest; the checkpoint and actor carry the digest."""
    import plants.systems.cartpole as cartpole
    from plants.systems import get_system
    from plants.task_digest import task_digest
    from training.checkpoint import checkpoint_state

    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    run = tmp_path / "tiny"
    digest = task_digest(get_system("cartpole"))
    assert checkpoint_state(run)["task_digest"] == digest
    assert json.loads((run / "checkpoint.json").read_text())["task_digest"] == digest
    assert load_actor(run / "actor.pt")[1]["extra"]["task_digest"] == digest
    before = (run / "model.zip").read_bytes()
    monkeypatch.setattr(cartpole, "FORCE_LIMIT", cartpole.FORCE_LIMIT * 2)
    with pytest.raises(RunError, match=f"task digest {digest}, now"):
        Trainer(tiny(tmp_path, max_env_steps=256, resume=True)).run()
    assert (run / "model.zip").read_bytes() == before
    monkeypatch.undo()
    assert Trainer(tiny(tmp_path, max_env_steps=256, resume=True)).run().env_steps == 256


def test_same_seed_reproduces_the_run(tmp_path):
    """Two runs with one seed give the same actor weights and the same metrics."""
    import torch

    a = Trainer(tiny(tmp_path, name="a", max_env_steps=2 * 128, seed=5)).run()
    b = Trainer(tiny(tmp_path, name="b", max_env_steps=2 * 128, seed=5)).run()
    wa, _ = load_actor(a.run_dir / "actor.pt")
    wb, _ = load_actor(b.run_dir / "actor.pt")
    for pa, pb in zip(wa.parameters(), wb.parameters()):
        assert torch.equal(pa, pb)
    ma = pd.read_csv(a.run_dir / "metrics.csv").drop(columns=["wall_s"])
    mb = pd.read_csv(b.run_dir / "metrics.csv").drop(columns=["wall_s"])
    pd.testing.assert_frame_equal(ma, mb)


@pytest.mark.slow
def test_interrupt_saves_a_checkpoint_and_resume_drops_unsaved_rows(tmp_path, monkeypatch):
    """Ctrl-C in iteration 3 (checkpoints every 2): the checkpoint holds all 3 iterations'
    steps; rows written after an older checkpoint are dropped on resume, not duplicated."""
    from training import run as run_mod

    calls = {"n": 0}
    original = run_mod._MetricsCallback._on_rollout_end

    def interrupting(self):
        original(self)
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt

    monkeypatch.setattr(run_mod._MetricsCallback, "_on_rollout_end", interrupting)
    with pytest.raises(KeyboardInterrupt):
        Trainer(tiny(tmp_path, max_env_steps=10 * 128, checkpoint_every=2)).run()
    d = tmp_path / "tiny"
    assert json.loads((d / "checkpoint.json").read_text())["env_steps"] == 3 * 128
    monkeypatch.setattr(run_mod._MetricsCallback, "_on_rollout_end", original)
    # pretend the process died after writing rows the checkpoint does not hold (the last one
    # half written)
    with open(d / "metrics.csv", "a") as f:
        f.write("4,512,9.0" + "," * (len(run_mod.METRIC_FIELDS) - 3) + "\n5,640,1")
    Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run()
    df = pd.read_csv(d / "metrics.csv")
    assert df["env_steps"].tolist() == [128, 256, 384, 512]


@pytest.mark.parametrize("resume", [False, True])
def test_a_run_killed_before_its_first_checkpoint_starts_afresh(tmp_path, resume):
    """config.json and a few metrics rows, no model.zip: --resume and a plain restart both
    train it from the start (nothing was saved that could be continued)."""
    cfg = tiny(tmp_path, max_env_steps=2 * 128)
    d = cfg.run_dir
    d.mkdir()
    (d / "config.json").write_text(cfg.to_json())
    (d / "metrics.csv").write_text("iteration,env_steps\n1,128\n")
    res = Trainer(tiny(tmp_path, max_env_steps=2 * 128, resume=resume)).run()
    assert res.env_steps == 256
    assert pd.read_csv(d / "metrics.csv")["iteration"].tolist() == [1, 2]


@pytest.mark.slow
def test_resume_ignores_a_broken_checkpoint_json(tmp_path):
    """model.zip carries the checkpoint's bookkeeping; checkpoint.json is a readable copy."""
    Trainer(tiny(tmp_path, max_env_steps=2 * 128)).run()
    (tmp_path / "tiny" / "checkpoint.json").write_text("{broken")
    assert Trainer(tiny(tmp_path, max_env_steps=3 * 128, resume=True)).run().env_steps == 384
    (tmp_path / "tiny" / "checkpoint.json").unlink()
    assert Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run().env_steps == 512


@pytest.mark.slow
def test_cli_resume_reuses_the_saved_config(tmp_path):
    """`--name X --resume` continues with the run's saved config; only given flags change."""
    from training.__main__ import parse

    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    cfg = parse(["--runs-dir", str(tmp_path), "--name", "tiny", "--resume",
                 "--max-env-steps", "256"])
    assert cfg.resume and cfg.n_envs == 16 and cfg.n_steps == 8 and cfg.max_env_steps == 256
    assert Trainer(cfg).run().env_steps == 256


@pytest.mark.parametrize("spelling", [["--preset", "train-min"], ["--preset=train-min"]])
def test_both_preset_spellings_give_the_same_config_json(tmp_path, spelling):
    """tyro parses --preset, so `--preset=X` is `--preset X` (it once was silently ignored)."""
    from training.__main__ import parse
    from training.presets import PRESETS

    cfg = parse([*spelling, "--runs-dir", str(tmp_path), "--name", "p", "--seed", "3"])
    same = parse(["--preset", "train-min", "--runs-dir", str(tmp_path), "--name", "p",
                  "--seed", "3"])
    assert cfg.to_json() == same.to_json()
    assert cfg.n_envs == PRESETS["train-min"]["n_envs"] and cfg.seed == 3


def test_help_is_fast_to_import_and_names_the_module():
    """--help imports neither torch nor MuJoCo, and its usage line has no absolute path."""
    import subprocess
    import sys

    code = ("import sys; from training.__main__ import main\n"
            "try: main(['--help'])\nexcept SystemExit: pass\n"
            "print('HEAVY', sorted(m for m in ('torch', 'mujoco', 'stable_baselines3') "
            "if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert "usage: python -m training " in res.stdout
    assert "HEAVY []" in res.stdout
    import re

    assert re.search(r"--preset \{None,[^}]*train-min", res.stdout), res.stdout
    assert "--activation {elu,relu,tanh}" in res.stdout


def test_progress_bar_counts_toward_the_stop_condition(tmp_path):
    """Issue 20 item 15: the bar counts env steps toward the budget (so tqdm shows a rate and an
    ETA) with or without a target; the target's success goes beside it (next test). Before, a
    run with a target had a bar of success (total 95, unit %) that stayed empty with no ETA."""
    from training.run import _progress_bar

    bar = _progress_bar(tiny(tmp_path, target_success=0.95, max_env_steps=60_000_000), 0)
    assert bar.total == 60_000_000 and bar.unit == "step"
    bar.close()
    bar = _progress_bar(tiny(tmp_path, max_env_steps=1000), 0)
    assert bar.total == 1000
    bar.close()


def test_the_bar_shows_success_toward_the_target_and_says_when_it_passes_the_budget(tmp_path):
    """An evaluation's success of the target beside the steps; the last whole iteration past
    the budget grows the bar to it (a bar whose n passes its total once failed to format at
    the very end of make train-min) and says by how much."""
    from plants.results import EvalResult
    from training.run import _progress_bar, _show_progress

    cfg = tiny(tmp_path, target_success=0.95, max_env_steps=1000)
    bar = _progress_bar(cfg, 0)
    ev = EvalResult(100, 0, {"pole_stable": 0.962}, 0.0, {})
    _show_progress(bar, cfg, 1, 512, 0.5, ev)
    assert bar.n == 512 and "eval 96.2% of 95% target" in bar.postfix
    assert "ETA" in str(bar) or "<" in str(bar)  # tqdm's remaining time
    _show_progress(bar, cfg, 2, 1024, 0.5, ev)
    assert bar.n == bar.total == 1024 and "24 steps past the budget" in bar.postfix
    bar.close()


def test_a_run_that_passes_its_budget_says_so(tmp_path, capsys):
    """An iteration is a whole rollout (16 envs x 8 steps = 128): a budget of 200 ends at 256,
    and the command says it went 56 steps past, not silently."""
    from training.__main__ import main

    rc = main(["--runs-dir", str(tmp_path), "--name", "t", "--max-env-steps", "200",
               *tiny_flags()])
    assert rc == 1  # the default target (95%) is not reached in 256 steps
    assert ("note: the last iteration ended 56 env steps past --max-env-steps 200"
            in capsys.readouterr().out)
