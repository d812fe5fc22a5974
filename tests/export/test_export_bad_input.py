"""python -m export on bad input, one case per way an input goes wrong: corrupted, truncated,
empty, wrong type, wrong shape, hostile pickle, unwritable output, a prefix that would break the
C. Each case asserts exit status 2, one stderr line naming the problem, and no output (neither
the destination nor a temporary beside it) left behind."""
from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import torch
from torch import nn

from tests.bad_input import (Hostile, assert_refused, flip_byte_in_member,
                             flip_compression_method, mark_member_as_folder, truncate)

REPO = Path(__file__).resolve().parents[2]


def _run_copy(run_dir: Path, tmp: Path) -> Path:
    d = tmp / "run"
    shutil.copytree(run_dir, d)
    return d


def _actor_payload(run_dir: Path, **changes) -> dict:
    payload = torch.load(run_dir / "actor.pt", weights_only=True)
    payload.update(changes)
    return payload


def _sb3_zip(src: Path, dst: Path, data=None, policy: bytes | None = None) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            body = zin.read(item.filename)
            if item.filename == "data" and data is not None:
                body = json.dumps(data).encode()
            if item.filename == "policy.pth" and policy is not None:
                body = policy
            zout.writestr(item, body)
    return dst


def _torch_bytes(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


# name -> build(run_dir, tmp) -> (args, words in the error line)
CASES = {}


def case(name):
    def register(fn):
        CASES[name] = fn
        return fn
    return register


@case("actor.pt corrupted (one flipped weight byte)")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    flip_byte_in_member(d / "actor.pt")
    return [str(d)], "fails its CRC check"


@case("actor.pt a weight member marked as a folder (CRCs hold, torch skips it)")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    mark_member_as_folder(d / "actor.pt", "data/0")
    return [str(d)], "/data/0 is marked as a folder"


@case("actor.pt a member's compression method flipped")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    flip_compression_method(d / "actor.pt", "data/1")
    return [str(d)], "data/1 has compression method 1"


@case("actor.pt weights changed under the digest written at save")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    p = _actor_payload(d)
    p["state_dict"]["0.bias"][0] += 1.0
    torch.save(p, d / "actor.pt")
    return [str(d)], "actor.pt: contents differ from the digest written at save"


@case("actor.pt truncated")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    truncate(d / "actor.pt")
    return [str(d)], "actor.pt: not a readable actor file"


@case("actor.pt empty")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    (d / "actor.pt").write_bytes(b"")
    return [str(d)], "actor.pt: not a readable actor file"


@case("actor.pt wrong type (a list)")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save([1, 2, 3], d / "actor.pt")
    return [str(d)], "not a tinypolicy.actor file"


@case("actor.pt sizes not integers")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save(_actor_payload(d, sizes=[10, "14", 1]), d / "actor.pt")
    return [str(d)], "layer widths must be positive integers"


@case("actor.pt declares 3e8 units (refused before allocating)")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save(_actor_payload(d, sizes=[10, 300_000_000, 1]), d / "actor.pt")
    return [str(d)], "layer width 300000000 over the limit of 1024"


@case("actor.pt a zero-width layer")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save(_actor_payload(d, sizes=[10, 0, 1]), d / "actor.pt")
    return [str(d)], "layer widths must be positive integers"


@case("actor.pt weights of the wrong shape")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    p = _actor_payload(d)
    p["state_dict"] = {**p["state_dict"], "0.weight": torch.zeros(14, 9)}
    torch.save(p, d / "actor.pt")
    return [str(d)], "0.weight has shape (14, 9)"


@case("actor.pt state_dict of the wrong type")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save(_actor_payload(d, state_dict=[1.0]), d / "actor.pt")
    return [str(d)], "state_dict is not a dict"


@case("actor.pt hostile pickle")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    torch.save(Hostile(tmp / "pwned"), d / "actor.pt")
    return [str(d)], "actor.pt: not a readable torch file (UnpicklingError)"


@case("config.json corrupted")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    (d / "config.json").write_text('{"system": "cartpole",')
    return [str(d)], "config.json: not valid JSON"


@case("config.json wrong type")
def _(run_dir, tmp):
    d = _run_copy(run_dir, tmp)
    (d / "config.json").write_text("[1, 2]")
    return [str(d)], "config.json: not a JSON object"


@case("run directory is a file")
def _(run_dir, tmp):
    (tmp / "run").write_text("x")
    return [str(tmp / "run")], "no such run directory"


@case("torch module Linear(10, 0)")
def _(run_dir, tmp):
    torch.save(nn.Sequential(nn.Linear(10, 0)), tmp / "m.pt")
    return ["--torch-module", str(tmp / "m.pt")], "layer 0 has 10 inputs and 0 outputs"


@case("torch module 2000 units wide")
def _(run_dir, tmp):
    torch.save(nn.Sequential(nn.Linear(10, 2000), nn.ELU(), nn.Linear(2000, 1)), tmp / "m.pt")
    return ["--torch-module", str(tmp / "m.pt")], "over the limit of 1024 (--max-width)"


@case("torch module truncated")
def _(run_dir, tmp):
    torch.save(nn.Sequential(nn.Linear(10, 4)), tmp / "m.pt")
    truncate(tmp / "m.pt", 0.7)
    return ["--torch-module", str(tmp / "m.pt")], "not a readable torch file"


@case("torch module corrupted")
def _(run_dir, tmp):
    torch.save(nn.Sequential(nn.Linear(10, 4)), tmp / "m.pt")
    flip_byte_in_member(tmp / "m.pt")
    return ["--torch-module", str(tmp / "m.pt")], "fails its CRC check"


@case("torch module hostile pickle")
def _(run_dir, tmp):
    torch.save(Hostile(tmp / "pwned"), tmp / "m.pt")
    return ["--torch-module", str(tmp / "m.pt")], "m.pt: not a readable torch file (UnpicklingError)"


@case("sb3 zip corrupted")
def _(run_dir, tmp):
    z = shutil.copy(run_dir / "model.zip", tmp / "m.zip")
    flip_byte_in_member(Path(z), "policy.pth")
    return ["--sb3-zip", str(z)], "fails its CRC check"


@case("sb3 zip policy.pth member marked as a folder")
def _(run_dir, tmp):
    pth = tmp / "policy.pth"
    pth.write_bytes(zipfile.ZipFile(run_dir / "model.zip").read("policy.pth"))
    mark_member_as_folder(pth, "data/0")
    z = _sb3_zip(run_dir / "model.zip", tmp / "m.zip", policy=pth.read_bytes())
    return ["--sb3-zip", str(z)], "policy.pth: corrupt policy.pth: member archive/data/0 is marked"


@case("sb3 zip empty")
def _(run_dir, tmp):
    (tmp / "m.zip").write_bytes(b"")
    return ["--sb3-zip", str(tmp / "m.zip")], "not a readable SB3 zip"


@case("sb3 zip data of the wrong type")
def _(run_dir, tmp):
    z = _sb3_zip(run_dir / "model.zip", tmp / "m.zip", data=[1, 2])
    return ["--sb3-zip", str(z)], "not an SB3 zip"


@case("sb3 zip hostile policy.pth")
def _(run_dir, tmp):
    z = _sb3_zip(run_dir / "model.zip", tmp / "m.zip", policy=_torch_bytes(Hostile(tmp / "pwned")))
    return ["--sb3-zip", str(z)], "policy.pth is not a readable torch state dict"


@case("sb3 zip odd layer key")
def _(run_dir, tmp):
    state = torch.load(io.BytesIO(zipfile.ZipFile(run_dir / "model.zip").read("policy.pth")),
                       weights_only=True)
    state["mlp_extractor.policy_net.x.weight"] = torch.zeros(2, 2)
    state["mlp_extractor.policy_net.0.weight"] = torch.zeros(0, 10)
    state["mlp_extractor.policy_net.0.bias"] = torch.zeros(0)
    z = _sb3_zip(run_dir / "model.zip", tmp / "m.zip", policy=_torch_bytes(state))
    return ["--sb3-zip", str(z)], "layer 0 has 10 inputs and 0 outputs"


@case("rsl_rl weights of the wrong type")
def _(run_dir, tmp):
    torch.save({"model_state_dict": {"actor.0.weight": "abc", "actor.0.bias": torch.zeros(1)}},
               tmp / "r.pt")
    return ["--rsl-rl", str(tmp / "r.pt")], "layer 0 weight is a str, not a tensor"


@case("rsl_rl wrong shape")
def _(run_dir, tmp):
    torch.save({"actor.0.weight": torch.zeros(4, 3, 2)}, tmp / "r.pt")
    return ["--rsl-rl", str(tmp / "r.pt")], "not (out, in) and (out,)"


@case("rsl_rl empty")
def _(run_dir, tmp):
    (tmp / "r.pt").write_bytes(b"")
    return ["--rsl-rl", str(tmp / "r.pt")], "not a readable torch file"


@case("unknown flag")
def _(run_dir, tmp):
    return [str(run_dir), "--nosuch"], "unrecognized arguments: --nosuch (see --help)"


@case("run folder with a name that is shell code")
def _(run_dir, tmp):
    hostile = tmp / "zz;touch pwned;"
    shutil.copytree(run_dir, hostile)
    return [str(hostile)], "is not a run name"


def _out_is_file(run_dir, tmp):
    (tmp / "out").write_text("mine")
    return [str(run_dir)], "exists and is not a folder"


def _parent_is_file(run_dir, tmp):
    (tmp / "parent").write_text("mine")
    return [str(run_dir), "--out", str(tmp / "parent" / "out")], "is not a folder"


def _not_an_export(run_dir, tmp):
    (tmp / "out").mkdir()
    (tmp / "out" / "thesis.tex").write_text("mine")
    return [str(run_dir)], "not an export (no export.json)"


def _read_only_fs(run_dir, tmp):
    return [str(run_dir), "--out", "/proc/tinypolicy-export"], "cannot create the output folder"


def _out_is_a_run(run_dir, tmp):
    run = tmp / "a-run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (run / "export.json").write_text("{}")  # even one that looks like an export
    return [str(run_dir), "--out", str(run)], "is a run folder"


OUTPUT_CASES = {"--out is a file": _out_is_file, "--out's parent is a file": _parent_is_file,
                "--out a folder that is not an export": _not_an_export,
                "--out a run folder": _out_is_a_run,
                "--out on a read-only filesystem": _read_only_fs}
PREFIXES = {"stdint": "C standard header", "assert": "C standard header",
            "math": "C standard header", "vector": "C++ header", "_x": "leading underscore",
            "int": "keyword", "Policy": "lower-case", "a__b": "double", "strong": "reserves",
            "p" * 30: "longer than"}


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_is_one_line(name, run_dir, tmp_path, capsys):
    from export.__main__ import main

    args, words = CASES[name](run_dir, tmp_path)
    out = tmp_path / "out"
    try:
        rc = main([*args, "--out", str(out), "--quiet"])
    except SystemExit as exc:  # argparse's refusals
        rc = exc.code
    assert_refused(rc, capsys.readouterr().err, words, "export",
                   [out, *tmp_path.glob(".out*"), tmp_path / "pwned"])


@pytest.mark.parametrize("name", list(OUTPUT_CASES))
def test_unwritable_output_is_one_line(name, run_dir, tmp_path, capsys):
    from export.__main__ import main

    args, words = OUTPUT_CASES[name](run_dir, tmp_path)
    if "--out" not in args:
        args += ["--out", str(tmp_path / "out")]
    before = sorted(p.name for p in tmp_path.iterdir())
    rc = main([*args, "--quiet", "--no-cost"])
    assert_refused(rc, capsys.readouterr().err, words, "export", list(tmp_path.glob(".*")))
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("prefix", list(PREFIXES))
def test_prefix_that_breaks_the_c_is_refused(prefix, run_dir, tmp_path, capsys):
    from export.__main__ import main

    out = tmp_path / "out"
    rc = main([str(run_dir), "--out", str(out), "--prefix", prefix, "--quiet", "--no-cost"])
    assert_refused(rc, capsys.readouterr().err, PREFIXES[prefix], "export", [out])


@pytest.mark.slow
def test_the_process_prints_one_line_and_debug_the_traceback(run_dir, tmp_path):
    """As a user runs it: a flipped byte is one stderr line and rc 2; --debug (or the
    environment variable) adds the traceback."""
    args, words = CASES["actor.pt corrupted (one flipped weight byte)"](run_dir, tmp_path)
    cmd = [sys.executable, "-m", "export", *args, "--out", str(tmp_path / "out"), "--no-cost"]
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert_refused(res.returncode, res.stderr, words, "export", [tmp_path / "out"])
    res = subprocess.run([*cmd, "--debug"], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "Traceback (most recent call last)" in res.stderr


def test_a_refusal_shows_no_library_warning(tmp_path):
    """Issue 20 item 7: torch.jit.load's deprecation warning (2 lines on stderr) is dropped when
    the command refuses the file: the one error line is all it prints."""
    (tmp_path / "empty.pt").write_bytes(b"")
    res = subprocess.run([sys.executable, "-m", "export", "--torchscript", str(tmp_path / "empty.pt"),
                          "--out", str(tmp_path / "out"), "--no-cost"], cwd=REPO,
                         capture_output=True, text=True, timeout=300,
                         env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONWARNINGS": "default"})
    assert_refused(res.returncode, res.stderr, "not a readable TorchScript file", "export",
                   [tmp_path / "out"])


def test_export_folder_is_world_readable_and_a_killed_export_is_cleaned(run_dir, tmp_path):
    """The export folder gets the umask's permissions (not mkdtemp's 0700), and the temporary
    a kill -9 left beside it (its pid no longer alive) goes with the next export."""
    from export.__main__ import main

    proc = subprocess.Popen(["sleep", "0"])
    proc.wait()
    stale = tmp_path / f".out.tmp-{proc.pid}-deadbeef"
    stale.mkdir()
    (stale / "policy.c").write_text("half")
    assert main([str(run_dir), "--out", str(tmp_path / "out"), "--no-cost", "--quiet"]) == 0
    assert (tmp_path / "out").stat().st_mode & 0o055 == 0o055
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


@pytest.mark.slow
def test_export_killed_mid_write_is_cleaned_by_the_next(run_dir, tmp_path):
    """kill -9 while the cost report builds (its temporary folder beside the destination): the
    destination is untouched, and the next export removes the temporary."""
    import signal
    import time

    from export.__main__ import main

    out = tmp_path / "out"
    assert main([str(run_dir), "--out", str(out), "--no-cost", "--quiet"]) == 0
    before = (out / "policy.c").read_text()
    p = subprocess.Popen([sys.executable, "-m", "export", str(run_dir), "--out", str(out),
                          "--quiet"], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    while p.poll() is None and not list(tmp_path.glob(".out.tmp-*/policy.c")):
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    assert list(tmp_path.glob(".out.tmp-*")), "the export finished before it could be killed"
    assert (out / "policy.c").read_text() == before
    assert main([str(run_dir), "--out", str(out), "--no-cost", "--quiet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
