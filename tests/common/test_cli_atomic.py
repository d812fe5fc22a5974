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
