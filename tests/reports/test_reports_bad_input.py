"""python -m reports on a damaged sweep folder: a trial's result.json, trial.json or
metrics.csv corrupted, truncated, empty, of the wrong type or shape, and unwritable output.
Each case asserts exit status 2, one stderr line naming the file, and no report written.
(Reports unpickle nothing themselves: actor files go through the export's loaders, whose
hostile-pickle cases are in tests/export/test_export_bad_input.py.)"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from reports import sweep
from reports.experiments import BUDGETS, plan
from reports.sweep import trial_states
from tests.bad_input import assert_refused, truncate
from tests.reports.synthetic import write_trial

QUICK = BUDGETS["quick"]


def _sweep(tmp: Path) -> Path:
    s = tmp / "sweep"
    for st in trial_states(QUICK, plan(QUICK, ("speed",)), s).values():
        write_trial(st.run_dir, [0.2, 0.97])
        (st.run_dir / "trial.json").write_text(st.trial_json)
    return s


def _trial(s: Path) -> Path:
    return sorted((s / "trials").iterdir())[0]


def _edit_json(path: Path, **changes) -> None:
    path.write_text(json.dumps({**json.loads(path.read_text()), **changes}))


CASES = {  # name -> (damage(trial folder), file named, words)
    "result.json corrupted": (lambda d: (d / "result.json").write_text('{"env_steps": 3,'),
                              "result.json", "not valid JSON"),
    "result.json truncated": (lambda d: truncate(d / "result.json"), "result.json",
                              "not valid JSON"),
    "result.json empty": (lambda d: (d / "result.json").write_text(""), "result.json",
                          "not valid JSON"),
    "result.json wrong type": (lambda d: (d / "result.json").write_text("[]"), "result.json",
                               "not a JSON object"),
    "result.json wrong shape": (lambda d: _edit_json(d / "result.json", env_steps="many"),
                                "result.json", '"env_steps" is a str, not int'),
    "result.json binary": (lambda d: (d / "result.json").write_bytes(b"\x80\x81"), "result.json",
                           "not UTF-8 text"),
    "trial.json wrong shape": (lambda d: _edit_json(d / "trial.json", config=[1]), "trial.json",
                               '"config" is a list, not dict'),
    "metrics.csv wrong shape": (lambda d: (d / "metrics.csv").write_text("a,b\n1,2\n"),
                                "metrics.csv", "no column 'iteration'"),
    "metrics.csv wrong type": (lambda d: (d / "metrics.csv").write_bytes(b"\x00\xff" * 64),
                               "metrics.csv", "not a metrics"),
}


# the sweep reads a trial's metrics only after training it: no metrics cases for it
RUNS = [(n, c) for n in CASES for c in ("report", "sweep")
        if not (c == "sweep" and CASES[n][1] == "metrics.csv")]


@pytest.mark.parametrize("name,command", RUNS)
def test_damaged_trial_is_one_line(name, command, tmp_path, capsys, monkeypatch):
    from reports.__main__ import main

    damage, file, words = CASES[name]
    monkeypatch.setattr(sweep, "connect", lambda *a, **k: pytest.fail("Ray started"))
    s = _sweep(tmp_path)
    damage(_trial(s))
    out = tmp_path / "report"
    rc = main([command, "--budget", "quick", "--experiments", "speed", "--sweep-dir", str(s),
               "--out", str(out), "--no-cost", "--no-progress"])
    err = capsys.readouterr().err
    assert_refused(rc, err, words, "reports", [out, s / "results.csv"])
    assert f"{file}:" in err


@pytest.mark.parametrize("where", ["a file", "inside a file"])
def test_unwritable_report_folder_is_one_line(where, tmp_path, capsys):
    from reports.__main__ import main

    s = _sweep(tmp_path)
    (tmp_path / "f").write_text("mine")
    out = tmp_path / "f" if where == "a file" else tmp_path / "f" / "report"
    rc = main(["report", "--budget", "quick", "--experiments", "speed", "--sweep-dir", str(s),
               "--out", str(out), "--no-cost"])
    assert_refused(rc, capsys.readouterr().err, "exists and is not a folder", "reports",
                   [s / "results.csv"])
    assert (tmp_path / "f").read_text() == "mine"
