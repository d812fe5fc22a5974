"""Issue 20 item 14: a quiet install. The wheel pip builds from pyproject.toml (what
``pip install -e .`` builds too) carries every subpackage and data file, and setuptools warns
about nothing (it used to: export.templates and export.runtime were "absent from packages")."""
from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_wheel_builds_without_warnings_and_holds_every_package(tmp_path):
    src = tmp_path / "src"
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout.split()
    for name in tracked:  # a clean copy: no build/ or egg-info of an earlier install
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(ROOT / name, src / name)
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "-v", "--no-deps",
                          "--no-build-isolation", "--no-index", "-w", str(tmp_path / "whl"),
                          str(src)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    log = res.stdout + res.stderr
    assert "BuildBackendWarning" not in log and "would be ignored" not in log, \
        [line for line in log.splitlines() if "Warning" in line or "ignored" in line][:5]
    (wheel,) = (tmp_path / "whl").glob("*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for need in ("plants/systems/cartpole.xml", "plants/systems/quadruped.py",
                 "sim/sil/harness.py", "export/formats/rsl_rl.py", "firmware/protocols/__init__.py",
                 "export/runtime/tinypolicy_runtime.h", "common/templates/export/policy.c.in"):
        assert need in names, need
