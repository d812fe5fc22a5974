"""python -m training (--resume) and python -m training.evaluate on a damaged run: corrupted,
truncated, empty, wrong type, wrong shape, hostile pickle, unwritable output. Each case asserts
exit status 2, one stderr line naming the problem, and the run folder left as it was."""
from __future__ import annotations

import base64
import json
import shutil
import zipfile
from pathlib import Path

import pytest

from tests.bad_input import (Hostile, assert_refused, flip_byte_in_member, mark_member_as_folder,
                             truncate)
from tests.training.test_run import TINY, tiny, tiny_flags


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    from training.run import Trainer

    root = tmp_path_factory.mktemp("trained")
    Trainer(tiny(root, max_env_steps=2 * 128)).run()
    return root / "tiny"


def _rewrite_zip(path: Path, **members: bytes) -> None:
    with zipfile.ZipFile(path) as z:
        items = {i.filename: z.read(i.filename) for i in z.infolist()}
    items.update(members)
    with zipfile.ZipFile(path, "w") as z:
        for name, body in items.items():
            z.writestr(name, body)


def _hostile_data(d: Path, key: str, marker: Path) -> None:
    import cloudpickle

    with zipfile.ZipFile(d / "model.zip") as z:
        data = json.loads(z.read("data"))
    data[key] = {":type:": "<class 'Hostile'>",
                 ":serialized:": base64.b64encode(cloudpickle.dumps(Hostile(marker))).decode()}
    _rewrite_zip(d / "model.zip", data=json.dumps(data).encode())


def _hostile_policy(d: Path, marker: Path) -> None:
    import io

    import torch

    buf = io.BytesIO()
    torch.save(Hostile(marker), buf)
    _rewrite_zip(d / "model.zip", **{"policy.pth": buf.getvalue()})


def _policy_member_as_folder(d: Path, t: Path) -> None:
    """Issue 20: policy.pth's first tensor marked as a folder; the CRCs hold, torch skips it."""
    pth = t / "policy.pth"
    with zipfile.ZipFile(d / "model.zip") as z:
        pth.write_bytes(z.read("policy.pth"))
    mark_member_as_folder(pth, "data/0")
    _rewrite_zip(d / "model.zip", **{"policy.pth": pth.read_bytes()})


# name -> (damage(run_dir, tmp), words in the error line)
RESUME_CASES = {
    "model.zip corrupted": (lambda d, t: flip_byte_in_member(d / "model.zip", "policy.pth"),
                            "fails its CRC check"),
    "model.zip policy.pth member marked as a folder": (
        _policy_member_as_folder, "corrupt checkpoint (policy.pth: corrupt policy.pth: member "),
    "model.zip truncated": (lambda d, t: truncate(d / "model.zip"), "corrupt checkpoint"),
    "model.zip empty": (lambda d, t: (d / "model.zip").write_bytes(b""), "corrupt checkpoint"),
    "model.zip wrong type": (lambda d, t: _rewrite_zip(d / "model.zip", data=b"[1, 2]"),
                             "data is not a mapping"),
    "model.zip hostile pickle in data": (lambda d, t: _hostile_data(d, "evil", t / "pwned"),
                                         "refusing to unpickle them"),
    "model.zip hostile policy.pth": (lambda d, t: _hostile_policy(d, t / "pwned"),
                                     "corrupt checkpoint"),
    "config.json corrupted": (lambda d, t: (d / "config.json").write_text('{"n_envs": 16,'),
                              "config.json: not valid JSON"),
    "config.json empty": (lambda d, t: (d / "config.json").write_text(""),
                          "config.json: not valid JSON"),
    "config.json wrong type": (lambda d, t: (d / "config.json").write_text("[16]"),
                               "config.json: not a JSON object"),
    "config.json wrong shape": (
        lambda d, t: (d / "config.json").write_text(json.dumps(
            {**json.loads((d / "config.json").read_text()), "actor_hidden": "14"})),
        "config.json: actor_hidden = '14' is not a tuple[int, ...]"),
    "config.json binary": (lambda d, t: (d / "config.json").write_bytes(b"\xff\xfe\x00"),
                           "config.json: not UTF-8 text"),
    "config.json missing": (lambda d, t: (d / "config.json").unlink(), "nothing to resume"),
}


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("name", list(RESUME_CASES))
def test_resume_of_a_damaged_run_is_one_line(name, trained, tmp_path, capsys):
    from training.__main__ import main

    d = tmp_path / "tiny"
    shutil.copytree(trained, d)
    damage, words = RESUME_CASES[name]
    damage(d, tmp_path)
    before = _snapshot(d)
    rc = main(["--runs-dir", str(tmp_path), "--name", "tiny", "--resume"])
    assert_refused(rc, capsys.readouterr().err, words, "training", [tmp_path / "pwned"])
    assert _snapshot(d) == before


@pytest.mark.parametrize("where", ["a file", "inside a file", "read-only filesystem"])
def test_unwritable_runs_dir_is_one_line(where, tmp_path, capsys):
    from training.__main__ import main

    (tmp_path / "f").write_text("mine")
    runs = {"a file": tmp_path / "f", "inside a file": tmp_path / "f" / "runs",
            "read-only filesystem": Path("/proc/tinypolicy-runs")}[where]
    rc = main(["--runs-dir", str(runs), "--name", "x", "--max-env-steps", "128", *tiny_flags()])
    assert_refused(rc, capsys.readouterr().err, str(runs), "training", [])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


FLAG_CASES = {
    "unknown flag": (["--nosuch"], "Unrecognized options: --nosuch (see --help)"),
    "not a number": (["--n-envs", "abc"], "Error parsing --n-envs"),
    "unknown choice": (["--activation", "gelu"], "invalid choice 'gelu'"),
    "run name that is shell code": (["--name", "zz;touch PWNED;"], "is not a run name"),
}


@pytest.mark.parametrize("name", list(FLAG_CASES))
def test_bad_flag_is_one_line(name, tmp_path, capsys):
    """Issue 20 items 5 and 7: tyro's error box folded into the boundary's one line, rc 2, and
    no run folder made."""
    from training.__main__ import main

    args, words = FLAG_CASES[name]
    rc = main(["--runs-dir", str(tmp_path / "runs"), *args])
    assert_refused(rc, capsys.readouterr().err, words, "training", [tmp_path / "runs"])


EVAL_CASES = {
    "actor.pt corrupted": (lambda d: flip_byte_in_member(d / "actor.pt"), "fails its CRC check"),
    "actor.pt truncated": (lambda d: truncate(d / "actor.pt"), "not a readable actor file"),
    "actor.pt empty": (lambda d: (d / "actor.pt").write_bytes(b""), "not a readable actor file"),
    "actor.pt missing": (lambda d: (d / "actor.pt").unlink(), "no such actor file"),
    "config.json wrong type": (lambda d: (d / "config.json").write_text('"x"'),
                               "not a JSON object"),
    "config.json wrong field": (
        lambda d: (d / "config.json").write_text(json.dumps(
            {**json.loads((d / "config.json").read_text()), "episode_seconds": -1.0})),
        "episode_seconds: must be a positive number"),
    "config.json other group": (
        lambda d: (d / "config.json").write_text(json.dumps(
            {**json.loads((d / "config.json").read_text()), "augmentation_group": "none"})),
        "actor.pt says 'both'"),
}


@pytest.mark.parametrize("name", list(EVAL_CASES))
def test_evaluate_of_a_damaged_run_is_one_line(name, trained, tmp_path, capsys):
    from training.evaluate import main

    d = tmp_path / "tiny"
    shutil.copytree(trained, d)
    damage, words = EVAL_CASES[name]
    damage(d)
    before = _snapshot(d)
    rc = main([str(d), "--episodes", "4"])
    assert_refused(rc, capsys.readouterr().err, words, "training.evaluate", [])
    assert _snapshot(d) == before


@pytest.mark.parametrize("args,words", [
    (["--nosuch"], "unrecognized arguments: --nosuch (see --help)"),
    (["--episodes", "x"], "invalid int value"),
])
def test_evaluate_bad_flag_is_one_line(args, words, trained, capsys):
    from training.evaluate import main

    with pytest.raises(SystemExit) as exc:
        main([str(trained), *args])
    assert_refused(exc.value.code, capsys.readouterr().err, words, "training.evaluate", [])


def test_evaluate_of_a_run_named_as_shell_code_is_one_line(trained, tmp_path, capsys):
    from training.evaluate import main

    d = tmp_path / "zz;touch PWNED;"
    shutil.copytree(trained, d)
    with pytest.raises(SystemExit) as exc:
        main([str(d), "--episodes", "4"])
    assert_refused(exc.value.code, capsys.readouterr().err, "is not a run name",
                   "training.evaluate", [])


def test_evaluate_hostile_actor_does_not_run(trained, tmp_path, capsys):
    import torch

    from training.evaluate import main

    d = tmp_path / "tiny"
    shutil.copytree(trained, d)
    torch.save(Hostile(tmp_path / "pwned"), d / "actor.pt")
    rc = main([str(d), "--episodes", "4"])
    assert_refused(rc, capsys.readouterr().err, "not a readable torch file", "training.evaluate",
                   [tmp_path / "pwned"])


def test_a_run_in_training_is_locked_and_a_killed_holder_does_not_block(tmp_path, capsys):
    """Issue 20 item 4: while a training process runs in runs/tiny, a second one with the same
    --name, fresh or --resume, is refused in one line naming the holder's pid, and its files are
    untouched; once the holder is killed (kill -9) the lock is free again."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from training.__main__ import main
    from training.run_folder import LOCK, lock

    root = Path(__file__).resolve().parents[2]
    holder = subprocess.Popen(
        [sys.executable, "-m", "training", "--runs-dir", str(tmp_path), "--name", "tiny",
         "--max-env-steps", "100000000", *tiny_flags()], cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)}, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    try:
        d = tmp_path / "tiny"
        for _ in range(1200):  # until it holds the lock and has written its config
            if ((d / LOCK).is_file() and (d / LOCK).read_text().strip() == str(holder.pid)
                    and (d / "config.json").is_file()):
                break
            assert holder.poll() is None, "the first training ended early"
            time.sleep(0.1)
        else:
            pytest.fail("the first training never took the lock")
        config = (d / "config.json").read_bytes()
        for extra in ([], ["--resume"]):
            rc = main(["--runs-dir", str(tmp_path), "--name", "tiny", "--max-env-steps", "128",
                       *tiny_flags(), *extra])
            assert_refused(rc, capsys.readouterr().err, f"pid {holder.pid}", "training", [])
        assert (d / "config.json").read_bytes() == config
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    os.close(lock(d))  # the kernel dropped the dead holder's lock


def test_a_full_disk_at_a_checkpoint_names_the_file(tmp_path):
    """Issue 20 item 7: a write that fails for lack of room (here RLIMIT_FSIZE: EFBIG, "File
    too large", which names no file) is one line naming the file it was writing."""
    import os
    import resource
    import signal
    import subprocess
    import sys

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # EFBIG instead of the signal's kill
        resource.setrlimit(resource.RLIMIT_FSIZE, (30_000, 30_000))  # model.zip is larger

    root = Path(__file__).resolve().parents[2]
    res = subprocess.run(
        [sys.executable, "-m", "training", "--runs-dir", str(tmp_path), "--name", "tiny",
         "--max-env-steps", "128", *tiny_flags()], cwd=root, preexec_fn=small_files,
        env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True, timeout=600)
    assert_refused(res.returncode, res.stderr, f"{tmp_path / 'tiny' / 'model.zip'}: File too large",
                   "training", [])
