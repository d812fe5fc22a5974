"""An honest cost report for any network: the stack bound covers libgcc's soft float on the
M0+, the labels follow the activations, and a network too large for the parts is refused
(with the number) before any work."""
from __future__ import annotations

import json

import pytest
import torch
from torch import nn

from export.network import ExportError, make_network
from export.pipeline import export
from export.sources import Source


def _source(tmp_path, mlp: nn.Sequential, name: str) -> Source:
    from export.sources import load_torch_module

    torch.save(mlp, tmp_path / f"{name}.pt")
    return load_torch_module(tmp_path / f"{name}.pt")


def test_stack_bound_covers_library_routines(exported):
    """On both targets the bound, libgcc's soft-float frames included on the M0+, is at least
    the emulator's high-water mark (it was 184 vs 216 B before they were counted)."""
    r = json.loads((exported.out_dir / "report.json").read_text())
    m0 = r["targets"]["cortex-m0plus"]["stack_bound_bytes"]
    assert "__aeabi_fadd" in m0["library_frames"] and m0["library_frames"]["__aeabi_fadd"] > 0
    for name, t in r["targets"].items():
        assert t["stack_bound_bytes"]["bytes"] >= t["stack_measured_bytes"], name
    md = (exported.out_dir / "report.md").read_text()
    assert "incl. linked libgcc/libm routines" in md
    assert "(exp: one per ELU unit, worst case: all 14 negative)" in md


def test_tanh_network_report(tmp_path):
    """A tanh network: no ELU wording, and the bound covers the measured stack."""
    torch.manual_seed(0)
    mlp = nn.Sequential(nn.Linear(6, 16), nn.Tanh(), nn.Linear(16, 2))
    src = _source(tmp_path, mlp, "tanh")
    r = export(src, tmp_path / "e").out_dir
    md = (r / "report.md").read_text()
    assert "ELU" not in md and "(exp: one per tanh unit (16))" in md
    rep = json.loads((r / "report.json").read_text())
    for name, t in rep["targets"].items():
        assert t["stack_bound_bytes"]["bytes"] >= t["stack_measured_bytes"], name


def test_size_guard_refuses_before_work(tmp_path, capsys):
    """A 302,001-parameter network is more flash than either part: refused at once with the
    number when the cost report is asked for; exported with a warning without it."""
    from export.__main__ import main

    layers = [(torch.zeros(1000, 300), torch.zeros(1000), "relu"),
              (torch.zeros(1, 1000), None, "none")]
    net = make_network(layers, "big")
    src = _source(tmp_path, net.to_torch(), "big")
    with pytest.raises(ExportError, match=r"need 1,208,004 B of flash .*cortex-m4f \(STM32F405RG: "
                                          r"1,048,576 B\)"):
        export(src, tmp_path / "big")
    assert not (tmp_path / "big").exists()
    rc = main(["--torch-module", str(tmp_path / "big.pt"), "--out", str(tmp_path / "b2"),
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "export with --no-cost" in err
    rc = main(["--torch-module", str(tmp_path / "big.pt"), "--out", str(tmp_path / "b3"),
               "--no-cost", "--quiet"])
    assert rc == 0 and "export: warning:" in capsys.readouterr().err
