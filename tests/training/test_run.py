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


def test_resume_continues_from_the_checkpoint(tmp_path):
    """A resumed run starts at the saved step count and appends to metrics.csv."""
    Trainer(tiny(tmp_path, max_env_steps=2 * 128)).run()
    res = Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run()
    assert res.env_steps == 4 * 128
    df = pd.read_csv(tmp_path / "tiny" / "metrics.csv")
    assert df["iteration"].tolist() == [1, 2, 3, 4]
    assert json.loads((tmp_path / "tiny" / "checkpoint.json").read_text())["env_steps"] == 512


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
    assert "corrupt checkpoint" in err and err.count("\n") == 1


def test_resume_refuses_a_different_architecture(tmp_path):
    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    with pytest.raises(RunError, match="actor_hidden"):
        Trainer(tiny(tmp_path, max_env_steps=256, resume=True, actor_hidden=(32,))).run()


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
    # pretend the process died after iteration 3's row but before its checkpoint
    ck = json.loads((d / "checkpoint.json").read_text())
    ck["env_steps"] = 2 * 128
    (d / "checkpoint.json").write_text(json.dumps(ck))
    Trainer(tiny(tmp_path, max_env_steps=4 * 128, resume=True)).run()
    df = pd.read_csv(d / "metrics.csv")
    assert df["env_steps"].tolist() == sorted(set(df["env_steps"].tolist()))


def test_cli_resume_reuses_the_saved_config(tmp_path):
    """`--name X --resume` continues with the run's saved config; only given flags change."""
    from training.__main__ import parse

    Trainer(tiny(tmp_path, max_env_steps=128)).run()
    cfg = parse(["--runs-dir", str(tmp_path), "--name", "tiny", "--resume",
                 "--max-env-steps", "256"])
    assert cfg.resume and cfg.n_envs == 16 and cfg.n_steps == 8 and cfg.max_env_steps == 256
    assert Trainer(cfg).run().env_steps == 256
