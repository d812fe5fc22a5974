"""The quadruped's augmented-vs-naive comparison from run folders: table at equal steps, PNG,
"open" with fewer than 5 seeds, one clear error for a folder that is not a quadruped run."""
import json

import numpy as np
import pandas as pd
import pytest

from reports import quadruped_compare as qc


def _run(tmp_path, name, group, seed, success):
    d = tmp_path / name
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"system": "quadruped", "seed": seed,
                                               "augmentation_group": group}))
    steps = np.arange(1, 21) * 307_200
    rows = {"iteration": np.arange(1, 21) * 25, "env_steps": steps,
            "eval_accurate_jump": success, "eval_height_reached": success,
            "eval_apex_error": np.full(20, 0.1), "eval_terminated": np.full(20, 0.5)}
    pd.DataFrame(rows).to_csv(d / "metrics.csv", index=False)
    return d


def test_table_at_equal_steps_and_png(tmp_path, capsys):
    runs = [_run(tmp_path, f"a{s}", "both", s, np.full(20, 0.4)) for s in (0, 1)]
    runs += [_run(tmp_path, f"n{s}", "none", s, np.full(20, 0.1)) for s in (0, 1)]
    out = tmp_path / "out"
    assert qc.main([str(r) for r in runs] + ["--out", str(out)]) == 0
    text = (out / "compare.md").read_text()
    assert "| 1M | 40.0 | 10.0 | 40.0 | 10.0 | 0.100 | 0.100 |" in text
    assert "| 6M |" in text and "open: fewer than 5 seeds" in text
    assert (out / "curves.png").stat().st_size > 10_000


def test_a_folder_that_is_not_a_quadruped_run_is_one_clear_error(tmp_path, capsys):
    d = tmp_path / "cart"
    d.mkdir()
    (d / "config.json").write_text(json.dumps({"system": "cartpole"}))
    (d / "metrics.csv").write_text("iteration\n")
    assert qc.main([str(d), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "not a quadruped one" in err and "Traceback" not in err
    assert qc.main([str(tmp_path / "missing")]) == 2


def test_a_run_named_as_shell_code_is_one_line(tmp_path, capsys):
    """Issue 20 item 5: every command that takes a run folder checks its name."""
    from tests.bad_input import assert_refused

    d = tmp_path / "quadruped-aug-s0;touch PWNED;"
    d.mkdir()
    with pytest.raises(SystemExit) as exc:
        qc.main([str(d), "--out", str(tmp_path / "o")])
    assert_refused(exc.value.code, capsys.readouterr().err, "is not a run name",
                   "reports.quadruped_compare", [tmp_path / "o"])
