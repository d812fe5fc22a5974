"""Issue 20 item 5: a run name never reaches make's shell lines as code. A copy of the Makefiles
in a temporary folder, with a run folder named ``train-min-zz;touch PWNED;``, runs the targets
for real (PY=true: nothing but the shell lines themselves runs) and PWNED must never appear."""
from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAKEFILES = ("Makefile", "export/export.mk", "firmware/firmware.mk", "sim/sil/sil.mk",
             "reports/reports.mk")
HOSTILE = "train-min-zz;touch PWNED;"


@pytest.fixture
def tree(tmp_path) -> Path:
    for name in MAKEFILES:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / name, tmp_path / name)
    (tmp_path / "runs" / "train-min-ok").mkdir(parents=True)
    time.sleep(0.01)  # the hostile folder is the newest: the one `ls -td` lists first
    (tmp_path / "runs" / HOSTILE).mkdir()
    (tmp_path / "runs" / "quadruped-aug-s0;>PWNED;").mkdir()  # make's wildcard splits at spaces
    return tmp_path


def make(tree: Path, *args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MAKE")}
    return subprocess.run(["make", "--no-print-directory", "PY=true", "VENV_STAMP=", *args],
                          cwd=tree, capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("target", ["export-c", "evaluate", "bench-export", "compare-quadruped",
                                    "report-quadruped", "bench-quadruped"])
def test_the_default_run_is_never_a_hostile_folder(tree, target):
    proc = make(tree, target)
    assert not (tree / "PWNED").exists(), proc.stdout + proc.stderr
    assert HOSTILE not in proc.stdout or f"'runs/{HOSTILE}'" in proc.stdout


@pytest.mark.parametrize("target", ["export-c", "evaluate", "firmware", "sil", "pil", "bench-sil"])
def test_a_hostile_run_given_by_hand_is_refused_before_any_shell_line(tree, target):
    proc = make(tree, target, f"RUN=runs/{HOSTILE}")
    assert not (tree / "PWNED").exists(), proc.stdout + proc.stderr
    assert proc.returncode == 2 and "only letters, digits" in proc.stderr, proc.stderr
    assert proc.stdout == "", proc.stdout


def test_values_are_quoted_as_one_shell_word(tree):
    """The quoting itself, on a value the guard lets through: a single quote."""
    proc = make(tree, "-n", "report-only", "REPORT_OUT=it's here;touch PWNED")
    assert "--out 'it'\\''s here;touch PWNED'" in proc.stdout, proc.stdout
    proc = make(tree, "report-only", "REPORT_OUT=it's here;touch PWNED")
    assert proc.returncode == 0 and not (tree / "PWNED").exists(), proc.stderr


def test_report_quick_removes_only_its_own_folder(tree):
    """Issue 20 item 2 in the Makefile: make report-quick starts from a fresh folder, removing
    the last one only when it wrote it (its marker, or an older run's REPORT.md)."""
    mine = tree / "notes"
    mine.mkdir()
    (mine / "thesis.tex").write_text("mine")
    proc = make(tree, "report-quick", "REPORT_QUICK_DIR=notes")
    assert proc.returncode == 2 and "refusing to remove it" in proc.stderr, proc.stderr
    assert (mine / "thesis.tex").read_text() == "mine"
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=quick").returncode == 0
    (tree / "quick" / "REPORT.md").write_text("old")
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=quick").returncode == 0
    assert sorted(p.name for p in (tree / "quick").iterdir()) == [".tinypolicy-output"]


def test_report_quick_never_removes_another_kind_of_output(tree):
    """Issue 20 item 2, replayed: ``make report-quick REPORT_QUICK_DIR=build/export/<run>``
    removed the export (and the notes a user kept in it): any marker let it go. Only a quick
    report's marker, an older one's empty marker or REPORT.md do."""
    from common.outputs import MARKER, marker_text

    for kind in ("an export", "a SIL output"):
        other = tree / "other"
        other.mkdir()
        (other / MARKER).write_text(marker_text(kind))
        (other / "NOTES.txt").write_text("mine")
        proc = make(tree, "report-quick", "REPORT_QUICK_DIR=other")
        assert proc.returncode == 2 and "refusing to remove it" in proc.stderr, proc.stderr
        assert (other / "NOTES.txt").read_text() == "mine"
        shutil.rmtree(other)
    old = tree / "old"  # an export of an older version: a marker that names no kind
    old.mkdir()
    (old / MARKER).write_text("written by tinypolicy; the tool may replace this folder\n")
    (old / "export.json").write_text("{}")
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=old").returncode == 2
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=quick").returncode == 0
    assert (tree / "quick" / MARKER).read_text() == marker_text("a quick report")
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=quick").returncode == 0
    (tree / "quick" / MARKER).write_text("")  # an older report-quick's marker
    assert make(tree, "report-quick", "REPORT_QUICK_DIR=quick").returncode == 0


def test_report_quadruped_quick_never_removes_another_kind_of_output(tree):
    """The quadruped's quick report shares report-quick's guard (reports.mk
    fresh_quick_report): an export's marker is another kind's, so the folder and the user's notes
    stay (its first guard took any marker at all)."""
    from common.outputs import MARKER, marker_text

    other = tree / "other"
    other.mkdir()
    (other / MARKER).write_text(marker_text("an export"))
    (other / "NOTES.txt").write_text("mine")
    proc = make(tree, "report-quadruped-quick", "QUADRUPED_QUICK_DIR=other")
    assert proc.returncode == 2 and "report-quadruped-quick: other holds files it did not write" \
        in proc.stderr, proc.stderr
    assert (other / "NOTES.txt").read_text() == "mine"
