"""python -m export: foreign inputs, and bad input as one clear line with no partial output."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torch import nn

from common.targets import PARITY_ATOL, SELF_TEST_TOL

REPO = Path(__file__).resolve().parents[2]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "export", *args, "--quiet"], cwd=REPO,
                          capture_output=True, text=True, timeout=300)


def _bad_inputs(tmp: Path, run_dir: Path) -> dict[str, tuple[list[str], str]]:
    torch.manual_seed(0)
    cases = {}
    torch.save(nn.Sequential(nn.Linear(3, 4), nn.Dropout(0.1), nn.Linear(4, 1)), tmp / "drop.pt")
    cases["unsupported layer"] = (["--torch-module", str(tmp / "drop.pt")], "Dropout")
    torch.save(nn.Sequential(nn.Linear(3, 4), nn.GELU(), nn.Linear(4, 1)), tmp / "gelu.pt")
    cases["unsupported activation"] = (["--torch-module", str(tmp / "gelu.pt")], "GELU")
    nan = nn.Sequential(nn.Linear(3, 4), nn.ELU(), nn.Linear(4, 1))
    with torch.no_grad():
        nan[2].weight[0, 1] = float("nan")
    torch.save(nan, tmp / "nan.pt")
    cases["nan weights"] = (["--torch-module", str(tmp / "nan.pt")], "NaN or Inf")
    torch.save(nn.Sequential(nn.Linear(3, 4), nn.ReLU(), nn.Linear(5, 1)), tmp / "chain.pt")
    cases["dims do not chain"] = (["--torch-module", str(tmp / "chain.pt")], "do not chain")
    cases["missing file"] = (["--torch-module", str(tmp / "nope.pt")], "no such")
    (tmp / "corrupt.pt").write_bytes(b"\x00not a torch file")
    cases["corrupt file"] = (["--torch-module", str(tmp / "corrupt.pt")], "not a readable")
    (tmp / "corrupt.zip").write_bytes(b"PK\x03\x04garbage")
    cases["corrupt sb3 zip"] = (["--sb3-zip", str(tmp / "corrupt.zip")], "not a readable SB3 zip")
    cases["system mismatch"] = (["--sb3-zip", str(run_dir / "model.zip"), "--system", "cartpole",
                                 "--augmentation-group", "none"], "takes 10 inputs")
    empty = tmp / "runs" / "empty"
    empty.mkdir(parents=True)
    (empty / "config.json").write_text("{}")
    cases["run without checkpoint"] = ([str(empty)], "no checkpoint")
    return cases


@pytest.mark.slow
def test_bad_input_one_line_no_partial_output(tmp_path, run_dir, capsys):
    """Each bad input exits non-zero with one stderr line naming the problem, and leaves neither
    the output directory nor a temporary one behind (in-process main(), as the CLI runs it)."""
    from export.__main__ import main

    for name, (args, words) in _bad_inputs(tmp_path, run_dir).items():
        out = tmp_path / "out" / name.replace(" ", "_")
        rc = main([*args, "--out", str(out), "--no-cost", "--quiet"])
        lines = capsys.readouterr().err.strip().splitlines()
        assert rc != 0, name
        assert len(lines) == 1 and lines[0].startswith("export: error:") and words in lines[0], \
            (name, lines)
        assert not out.exists(), name
        assert not list((tmp_path / "out").glob(".*")) if (tmp_path / "out").exists() else True


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["torch-module", "sb3-zip", "rsl-rl"])
def test_foreign_actor_exports(tmp_path, run_dir, kind):
    """A plain Sequential, the SB3 zip and an rsl_rl checkpoint export to policy_infer (bare,
    with the self-test); with --system/--augmentation-group the SB3 zip gives policy_step."""
    from export.measure.cpolicy import CPolicy

    mlp = nn.Sequential(nn.Linear(10, 14), nn.ELU(), nn.Linear(14, 1))
    if kind == "torch-module":
        torch.save(mlp, tmp_path / "m.pt")
        args = ["--torch-module", str(tmp_path / "m.pt")]
    elif kind == "sb3-zip":
        args = ["--sb3-zip", str(run_dir / "model.zip"), "--system", "cartpole",
                "--augmentation-group", "both"]
    else:
        sd = {f"actor.{k}": v for k, v in mlp.state_dict().items()}
        sd.update({"critic.0.weight": torch.zeros(4, 10), "std": torch.ones(1)})
        torch.save({"model_state_dict": sd, "iter": 5}, tmp_path / "model_5.pt")
        args = ["--rsl-rl", str(tmp_path / "model_5.pt")]
    out = tmp_path / "out"
    res = run_cli(*args, "--out", str(out), "--no-cost")
    assert res.returncode == 0, res.stderr
    header = (out / "policy.h").read_text()
    assert "int policy_infer(const float in[POLICY_IN_DIM], float out[POLICY_OUT_DIM]);" in header
    assert ("int policy_step(" in header) == (kind == "sb3-zip")
    c = CPolicy.build(out)
    assert c.self_test() <= SELF_TEST_TOL
    if kind != "sb3-zip":
        x = torch.randn(64, 10)
        rc, y = c.infer(x.numpy())
        assert (rc == 0).all() and abs(y - mlp(x).detach().numpy()).max() <= PARITY_ATOL


@pytest.mark.slow
def test_run_export_via_cli_prints_table(tmp_path, run_dir):
    """python -m export RUN --out DIR writes the files and prints the report table."""
    out = tmp_path / "e"
    res = subprocess.run([sys.executable, "-m", "export", str(run_dir), "--out", str(out)],
                         cwd=REPO, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "network computations (thesis eq. 3.5) | 182" in res.stdout
    for f in ("policy.h", "policy.c", "policy_vectors.h", "policy_eigen.hpp", "report.json",
              "report.md", "export.json"):
        assert (out / f).is_file(), f
