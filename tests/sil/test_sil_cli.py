"""python -m sim.sil's error boundary (issue 10): every bad input gives one line on stderr and
rc 2, no traceback, no output folder; --debug (or TINYPOLICY_DEBUG=1) shows the traceback; the
policy dir must be this run's export of this actor.pt; a firmware killed mid-episode is named."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim.sil.__main__ import main
from tests.firmware.conftest import ROOT
from training.untrained_run import make_run


def run_main(capsys, argv) -> tuple[int, str]:
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    return rc, capsys.readouterr().err


def edited_export(sil_export: Path, tmp_path: Path, **changes) -> Path:
    """A copy of the export with export.json changed (a key set to None is removed; changes
    == {"replace": X} writes X as the whole manifest)."""
    out = tmp_path / "export"
    shutil.copytree(sil_export, out)
    manifest = json.loads((out / "export.json").read_text())
    if "replace" in changes:
        manifest = changes["replace"]
    else:
        for k, v in changes.items():
            manifest.pop(k) if v is None else manifest.__setitem__(k, v)
    (out / "export.json").write_text(json.dumps(manifest))
    return out


def other_run(sil_run_dir: Path, tmp_path: Path, name: str = "another-run") -> Path:
    run = tmp_path / name
    run.mkdir()
    for f in ("actor.pt", "config.json"):
        shutil.copy(sil_run_dir / f, run / f)
    return run


def file_edited_after_export(sil_export: Path, tmp_path: Path, name: str = "policy.c",
                             remove: bool = False) -> Path:
    """A copy of the export with one file edited (or removed), export.json as it was."""
    out = tmp_path / "export"
    shutil.copytree(sil_export, out)
    if remove:
        (out / name).unlink()
    else:
        with open(out / name, "a") as f:
            f.write("/* edited */\n")
    return out


def stamped_binary(built: Path, tmp_path: Path, export_sha256: str | None, name: str) -> Path:
    """A copy of a built firmware binary with a stamp naming ``export_sha256`` (None: none)."""
    from firmware.stamp import stamp_path

    binary = tmp_path / name
    shutil.copy(built, binary)
    if export_sha256 is not None:
        stamp = json.loads(stamp_path(built).read_text())
        stamp_path(binary).write_text(json.dumps({**stamp, "export_sha256": export_sha256}))
    return binary


CASES = {
    "an export file edited after the export": lambda r, e, f, t: (
        [r, "--policy-dir", file_edited_after_export(e, t), "--firmware", f],
        "policy.c: differs from the sha256 that export.json records"),
    "an export file missing": lambda r, e, f, t: (
        [r, "--policy-dir", file_edited_after_export(e, t, "policy.h", remove=True),
         "--firmware", f], "export/policy.h: missing"),
    "export.json edited (its own digest)": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, math="edited"), "--firmware", f],
        "export.json: differs from its own digest"),
    "export without file digests (an older export)": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, files=None, export_sha256=None), "--firmware", f],
        "records no file digests"),
    "pil ELF without the stamp of its export": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--tiers", "c,pil", "--pil-elf",
         stamped_binary(f, t, None, "firmware.elf")], "no firmware.elf.export.json beside it"),
    "pil ELF built from another export": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--tiers", "c,pil", "--pil-elf",
         stamped_binary(f, t, "0" * 64, "firmware.elf")], "was built from another export"),
    "host firmware built from another export": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--firmware", stamped_binary(f, t, "0" * 64, "firmware")],
        "was built from another export"),
    "episode-steps 0": lambda r, e, f, t: ([r, "--policy-dir", e, "--episode-steps", "0"],
                                          "--episode-steps"),
    "episodes 0": lambda r, e, f, t: ([r, "--policy-dir", e, "--episodes", "0"], "--episodes"),
    "episodes beyond memory": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--episodes", "1000000000", "--tiers", "torch"],
        "--episodes 1000000000 of 600 steps, tiers torch: needs about"),
    "episode steps beyond memory": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--episode-steps", "1000000000", "--tiers", "torch"],
        "needs about"),
    "unknown tier": lambda r, e, f, t: ([r, "--policy-dir", e, "--tiers", "c,gpu"], "--tiers"),
    "unknown flag": lambda r, e, f, t: ([r, "--policy-dir", e, "--nosuch"],
                                        "unrecognized arguments: --nosuch (see --help)"),
    "run name that is shell code": lambda r, e, f, t: ([other_run(r, t, "zz;touch PWNED;")],
                                                       "is not a run name"),
    "no run": lambda r, e, f, t: ([t / "nope", "--policy-dir", e, "--firmware", f],
                                  "no such run directory"),
    "default policy dir missing": lambda r, e, f, t: ([other_run(r, t, "never-exported")],
                                                      "build/export/never-exported"),
    "export.json is {}": lambda r, e, f, t: ([r, "--policy-dir", edited_export(e, t, replace={}),
                                              "--firmware", f], "not an export manifest"),
    "export.json is a list": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, replace=[1]), "--firmware", f],
        "not an export manifest"),
    "export.json with a wrong prefix type": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, prefix=5), "--firmware", f],
        "not an export manifest"),
    "bare-network export": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, full_policy=False, system=None), "--firmware", f],
        "bare-network export"),
    "export of another run": lambda r, e, f, t: (
        [other_run(r, t), "--policy-dir", e, "--firmware", f], "not from 'another-run'"),
    "export of another actor": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, actor_sha256="0" * 64), "--firmware", f],
        "another actor.pt"),
    "export without actor hash": lambda r, e, f, t: (
        [r, "--policy-dir", edited_export(e, t, actor_sha256=None), "--firmware", f],
        "does not record its run and actor"),
    "no firmware binary": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--firmware", t / "firmware", "--tiers", "firmware"],
        "no firmware binary"),
    "closed TCP port": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--no-spawn", "--channel", "socket://127.0.0.1:1", "--tiers",
         "firmware"], "cannot open the CAN bus"),
    "no such serial device": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--no-spawn", "--channel", "/dev/nonexistent", "--tiers",
         "firmware"], "cannot open the CAN bus"),
    "socketcan without the interface": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--no-spawn", "--interface", "socketcan", "--channel",
         "vcan-none", "--tiers", "firmware"], "cannot open the CAN bus"),
    "spawned firmware without the interface": lambda r, e, f, t: (
        [r, "--policy-dir", e, "--firmware", f, "--interface", "socketcan", "--channel",
         "vcan-none", "--tiers", "firmware"], "did not start"),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_gives_one_line(capsys, sil_run_dir, sil_export, sil_firmware, tmp_path,
                                  monkeypatch, case):
    """rc 2, exactly one stderr line that names the problem, and no output folder."""
    monkeypatch.delenv("TINYPOLICY_DEBUG", raising=False)
    argv, says = CASES[case](sil_run_dir, sil_export, sil_firmware, tmp_path)
    out = tmp_path / "out"
    rc, err = run_main(capsys, [*argv, "--out", out, "--episodes", "1", "--episode-steps", "5"]
                       if "--episode" not in " ".join(map(str, argv)) else [*argv, "--out", out])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("sil: "), err
    assert says in lines[0]
    assert not out.exists()


def test_debug_shows_the_traceback(sil_run_dir, sil_export, tmp_path):
    """TINYPOLICY_DEBUG=1 re-raises the one-line error as a traceback (rc 1)."""
    proc = subprocess.run([sys.executable, "-m", "sim.sil", str(other_run(sil_run_dir, tmp_path)),
                           "--policy-dir", str(sil_export)], cwd=ROOT, capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(ROOT),
                                          "TINYPOLICY_DEBUG": "1"})
    assert proc.returncode == 1 and "Traceback" in proc.stderr and "SilError" in proc.stderr


def test_firmware_killed_mid_run_is_named(sil_run_dir, sil_export, sil_firmware, tmp_path):
    """kill -9 of the spawned firmware during a long run: rc 2 and one line naming the firmware's
    end, the tier, the episode and the step (not a python-can traceback)."""
    proc = subprocess.Popen([sys.executable, "-m", "sim.sil", str(sil_run_dir), "--policy-dir",
                             str(sil_export), "--firmware", str(sil_firmware), "--tiers",
                             "firmware", "--episodes", "10000"], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    firmware = None
    def is_firmware(pid: str) -> bool:
        try:  # other children (the C tier's compiler) come and go
            return Path(f"/proc/{pid}/exe").resolve(strict=True) == sil_firmware.resolve()
        except OSError:
            return False

    for _ in range(600):
        pids = children.read_text().split() if children.exists() else []
        firmware = next((int(p) for p in pids if is_firmware(p)), None)
        if firmware is not None:
            break
        time.sleep(0.1)
    assert firmware is not None, "the SIL never started its firmware"
    time.sleep(1.0)  # let it fly a few episodes; any moment is a valid moment to die
    os.kill(firmware, signal.SIGKILL)
    out, err = proc.communicate(timeout=300)
    lines = err.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, err
    assert "killed by signal 9" in lines[0] and "firmware tier, episode" in lines[0], lines[0]


def test_a_c_tier_that_disagrees_with_torch_fails(capsys, sil_run_dir, tmp_path):
    """Issue 20, item 3: another run's C under an export.json that claims this run (sealed
    again, so every digest holds): the SIL exits 1 naming the C tier's difference to torch,
    without --bench."""
    from export.manifest import DIGEST_KEY, FILES_KEY, seal
    from export.pipeline import export
    from export.sources import load_run, sha256

    other = make_run(tmp_path / "runs" / "other-seed", seed=7)
    out = export(load_run(other), tmp_path / "export", cost=False).out_dir
    manifest = json.loads((out / "export.json").read_text())
    manifest.update(run=sil_run_dir.name, actor_sha256=sha256(sil_run_dir / "actor.pt"))
    manifest = {k: v for k, v in manifest.items() if k not in (DIGEST_KEY, FILES_KEY)}
    (out / "export.json").write_text(json.dumps(seal(manifest, out)))
    rc = main([str(sil_run_dir), "--policy-dir", str(out), "--tiers", "torch,c",
               "--episodes", "2", "--episode-steps", "30"])
    printed = capsys.readouterr().out
    assert rc == 1, printed
    assert "c: action differs from torch by" in printed and "> 1e-05" in printed, printed


def _out_user_folder(run, t):
    (t / "mine").mkdir()
    (t / "mine" / "thesis.tex").write_text("mine")
    return t / "mine", "not a SIL output"


def _out_file(run, t):
    (t / "notes.txt").write_text("mine")
    return t / "notes.txt", "exists and is not a folder"


def _out_symlink(run, t):
    (t / "real").mkdir()
    (t / "real" / "thesis.tex").write_text("mine")
    (t / "link").symlink_to(t / "real")
    return t / "link", "is a symlink"


def _out_run_folder(run, t):
    return run, "is a run folder"


OUT_CASES = {"--out a folder of the user's": _out_user_folder, "--out a file": _out_file,
             "--out a symlink": _out_symlink, "--out the run folder itself": _out_run_folder}


@pytest.mark.parametrize("case", list(OUT_CASES))
def test_out_the_tool_did_not_make_is_refused_before_any_work(capsys, tmp_path, monkeypatch,
                                                              case):
    """Issue 20 item 2: --out is checked first (the policy dir here does not even exist), in
    one line, and every file there is left exactly as it was."""
    from training.untrained_run import make_run

    monkeypatch.delenv("TINYPOLICY_DEBUG", raising=False)
    run = make_run(tmp_path / "runs" / "fixture")
    out, says = OUT_CASES[case](run, tmp_path)
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    rc, err = run_main(capsys, [run, "--policy-dir", tmp_path / "no-export", "--out", out,
                                "--tiers", "torch", "--episodes", "1", "--episode-steps", "5"])
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("sil: "), err
    assert says in lines[0] and str(out) in lines[0], lines[0]
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    assert not list(tmp_path.glob(".*"))


def test_an_earlier_sil_output_is_replaced(capsys, sil_run_dir, sil_export, tmp_path):
    """The folder a SIL run made (marked as the tool's) is the one kind it replaces."""
    out = tmp_path / "out"
    argv = [sil_run_dir, "--policy-dir", sil_export, "--out", out, "--tiers", "torch,c",
            "--episodes", "1", "--episode-steps", "5"]
    assert run_main(capsys, argv)[0] == 0
    assert (out / "summary.json").is_file() and (out / ".tinypolicy-output").is_file()
    (out / "summary.json").write_text("old")
    assert run_main(capsys, argv)[0] == 0
    assert (out / "summary.json").read_text() != "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
