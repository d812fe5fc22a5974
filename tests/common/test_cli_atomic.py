"""The shared error boundary (common.cli) and the atomic write (common.atomic)."""
from __future__ import annotations

import subprocess

import pytest

from common import cli
from common.atomic import atomic_path, atomic_write


def _raiser(exc):
    def main(argv):
        assert cli.DEBUG_FLAG not in argv  # the boundary takes it off
        raise exc
    return main


@pytest.mark.parametrize("exc,rc,line", [
    (cli.UserError("a.pt: bad\nsecond line"), 2, "prog: error: a.pt: bad second line"),
    (FileNotFoundError(2, "No such file or directory", "x/y.json"), 2,
     "prog: error: x/y.json: No such file or directory"),
    (KeyError("oops"), 1, "prog: internal error: KeyError: 'oops' (rerun with --debug"),
])
def test_one_line_per_failure(exc, rc, line, capsys, monkeypatch):
    monkeypatch.delenv(cli.DEBUG_ENV, raising=False)
    assert cli.run("prog", _raiser(exc), ["x"]) == rc
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(line), err


@pytest.mark.parametrize("how", ["flag", "env"])
def test_debug_shows_the_traceback(how, capsys, monkeypatch):
    monkeypatch.setenv(cli.DEBUG_ENV, "1" if how == "env" else "0")
    argv = ["x", cli.DEBUG_FLAG] if how == "flag" else ["x"]
    assert cli.run("prog", _raiser(cli.UserError("bad")), argv) == 2
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and err.endswith("prog: error: bad\n")


def test_atomic_write_replaces_whole_and_cleans_a_killed_writers_temporary(tmp_path):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f"a.tmp-{dead.pid}-00000000.json"
    stale.write_text("half")
    atomic_write(tmp_path / "a.json", "{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "a.json") as tmp:
            tmp.write_text("{partial")
            raise RuntimeError("writer failed")
    assert (tmp_path / "a.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_outputs_replace_only_what_the_tool_marked(tmp_path):
    """Issue 20 item 2: a marked (or empty, or new) folder is replaced by a complete output; a
    user's folder, a file, a symlink and a run folder are refused and left untouched; a failed
    output leaves the old one and no temporary."""
    from common.outputs import MARKER, OutputError, check_output, staged_output

    with staged_output(tmp_path / "out") as tmp:
        (tmp / "a.txt").write_text("1")
    assert (tmp_path / "out" / MARKER).is_file()
    with pytest.raises(RuntimeError), staged_output(tmp_path / "out") as tmp:
        (tmp / "a.txt").write_text("half")
        raise RuntimeError
    assert (tmp_path / "out" / "a.txt").read_text() == "1"
    with staged_output(tmp_path / "out") as tmp:
        (tmp / "a.txt").write_text("2")
    assert (tmp_path / "out" / "a.txt").read_text() == "2"
    (tmp_path / "user").mkdir()
    (tmp_path / "user" / "thesis.tex").write_text("mine")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_text("{}")
    (tmp_path / "run" / MARKER).write_text("")
    (tmp_path / "file").write_text("mine")
    (tmp_path / "link").symlink_to(tmp_path / "out")
    for name, says in (("user", "not an output"), ("run", "run folder"),
                       ("file", "not a folder"), ("link", "symlink")):
        with pytest.raises(OutputError, match=says):
            check_output(tmp_path / name)
    assert (tmp_path / "user" / "thesis.tex").read_text() == "mine"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file", "link", "out", "run", "user"]


def test_an_output_of_one_kind_never_replaces_another(tmp_path):
    """Issue 20 item 2, replayed: ``sim.sil RUN --out build/export/<run>`` (the export it flies)
    replaced the export with its summary, since every kind of output had the same marker. The
    marker names its kind; another kind is refused, and a marker of an older version (no kind)
    counts only beside the kind's own files (``legacy``)."""
    from common.outputs import MARKER, OutputError, check_output, staged_output

    with staged_output(tmp_path / "exp", ("export.json",), "an export") as tmp:
        (tmp / "export.json").write_text("{}")
    check_output(tmp_path / "exp", ("export.json",), "an export")  # the same kind: replaceable
    with pytest.raises(OutputError, match="holds an export, not a SIL output"):
        check_output(tmp_path / "exp", ("summary.json",), "a SIL output")
    with pytest.raises(OutputError, match="holds an export"):
        with staged_output(tmp_path / "exp", ("summary.json",), "a SIL output") as tmp:
            (tmp / "summary.json").write_text("{}")
    assert (tmp_path / "exp" / "export.json").is_file()
    old = tmp_path / "old"  # an export of an older version: a marker without a kind
    old.mkdir()
    (old / MARKER).write_text("written by tinypolicy; the tool may replace this folder\n")
    (old / "export.json").write_text("{}")
    check_output(old, ("export.json",), "an export")
    with pytest.raises(OutputError, match="not a SIL output"):
        check_output(old, ("summary.json",), "a SIL output")


@pytest.mark.parametrize("box", [
    "╭─ Unrecognized options ─╮\n│ Unrecognized options: --x │\n│ ───── │\n│ For full helptext, run p --help │\n╰──╯",
    " Unrecognized options \n -------- \n  Unrecognized options: --x \n  ------\n  For full helptext, run p --help \n",
])
def test_a_boxed_error_folds_into_one_line(box):
    """Issue 20 item 7: tyro's box, drawn with lines (a terminal) or without (a pipe)."""
    assert cli.fold_box(box) == "Unrecognized options: --x"


def test_argparse_errors_are_one_line(capsys):
    """Issue 20 item 7: no usage block, the problem and a pointer to --help, exit 2."""
    ap = cli.ArgumentParser(prog="python -m thing", name="thing")
    ap.add_argument("--n", type=int)
    with pytest.raises(SystemExit) as exc:
        ap.parse_args(["--n", "x"])
    assert exc.value.code == 2
    assert capsys.readouterr().err == ("thing: error: argument --n: invalid int value: 'x' "
                                       "(see --help)\n")
