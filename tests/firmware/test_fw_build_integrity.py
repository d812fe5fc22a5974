"""The firmware build trusts only a sealed export (issue 20, item 2): ``make firmware`` (its first
step, python -m firmware.gen) refuses an export whose files differ from export.json before
compiling anything, and each binary it links gets a stamp naming the export it came from."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from firmware.stamp import stamp_path
from tests.firmware.conftest import ROOT, make
from training.untrained_run import make_run


@pytest.fixture(scope="module")
def run_export(tmp_path_factory) -> Path:
    from export.pipeline import export
    from export.sources import load_run

    tmp = tmp_path_factory.mktemp("fw_integrity")
    return export(load_run(make_run(tmp / "runs" / "fw-run")), tmp / "export" / "fw-run",
                  cost=False).out_dir


def _edited(run_export: Path, tmp_path: Path) -> Path:
    d = tmp_path / "fw-run"
    shutil.copytree(run_export, d)
    with open(d / "policy.c", "a") as f:
        f.write("float policy_backdoor = 1.0f;\n")
    return d


@pytest.mark.parametrize("command", [
    ["make", "--no-print-directory", "-s", "firmware"],
    [sys.executable, "-m", "firmware.gen", "--out", "{build}/link"],
    [sys.executable, "-m", "firmware.gen_link", "--out", "{build}/link"],
], ids=["make firmware", "firmware.gen", "firmware.gen_link"])
def test_an_export_edited_after_the_export_is_not_built(run_export, tmp_path, command):
    policy, build = _edited(run_export, tmp_path), tmp_path / "build"
    cmd = [c.format(build=build) for c in command]
    cmd += ([f"POLICY_DIR={policy}", f"FW_BUILD={build}", f"PY={sys.executable}"]
            if cmd[0] == "make" else ["--policy-dir", str(policy)])
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = [line for line in proc.stderr.splitlines() if not line.startswith("make")]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "policy.c: differs from the sha256 that export.json records" in lines[0]
    assert not list(build.rglob("firmware*")), "built from an export that does not verify"


def test_each_binary_records_the_export_it_was_built_from(run_export, tmp_path):
    manifest = json.loads((run_export / "export.json").read_text())
    targets = ["firmware"] + (["firmware-m4"] if shutil.which("arm-none-eabi-gcc") else [])
    make(*targets, POLICY_DIR=str(run_export), FW_BUILD=str(tmp_path))
    binaries = [tmp_path / "fw-run/host/firmware", tmp_path / "fw-run/m4/firmware.elf"]
    for binary in binaries[:len(targets)]:
        stamp = json.loads(stamp_path(binary).read_text())
        assert stamp["export_sha256"] == manifest["export_sha256"]
        assert stamp["policy_dir"] == str(run_export)
