"""export.json seals the export (issue 20, item 2): the sha256 of every file it wrote and its
own digest, which ``export.manifest.verify`` checks for every later stage; a sweep flips every
byte of a small export's files and asserts each flip is refused or provably harmless."""
from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import pytest
import torch
from torch import nn

from export.errors import ExportError
from export.manifest import DIGEST_KEY, FILES_KEY, manifest_digest, verify


@pytest.fixture(scope="module")
def small_export(tmp_path_factory) -> Path:
    """A bare 3-2-1 network's export, without the cost report: 8 files, ~33 kB."""
    from export.pipeline import export
    from export.sources import load_torch_module

    tmp = tmp_path_factory.mktemp("small")
    torch.manual_seed(0)
    torch.save(nn.Sequential(nn.Linear(3, 2), nn.ELU(), nn.Linear(2, 1)), tmp / "tiny.pt")
    return export(load_torch_module(tmp / "tiny.pt"), tmp / "export", cost=False).out_dir


def test_export_json_records_every_file_and_itself(small_export, run_dir, tmp_path):
    from export.pipeline import export
    from export.sources import load_run

    for out in (small_export, export(load_run(run_dir), tmp_path / "run", cost=False).out_dir):
        manifest = json.loads((out / "export.json").read_text())
        written = sorted(p.name for p in out.iterdir() if p.name != "export.json")
        assert sorted(manifest[FILES_KEY]) == written
        for name, digest in manifest[FILES_KEY].items():
            assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest
        assert manifest[DIGEST_KEY] == manifest_digest(manifest)
        assert verify(out) == manifest
    assert manifest["actor_sha256"] == hashlib.sha256((run_dir / "actor.pt").read_bytes()).hexdigest()


@pytest.mark.parametrize("damage, words", [
    (lambda d: (d / "policy.c").write_text("int x;\n"), "policy.c: differs from the sha256"),
    (lambda d: (d / "policy_vectors.h").unlink(), "policy_vectors.h: missing from the export"),
    (lambda d: (d / "export.json").write_text(
        (d / "export.json").read_text().replace('"prefix": "policy"', '"prefix": "polica"')),
     "export.json: differs from its own digest"),
    (lambda d: (d / "export.json").write_text("{"), "export.json: not valid JSON"),
    (lambda d: (d / "export.json").unlink(), "no export.json"),
])
def test_a_damaged_export_is_refused_naming_the_file(small_export, tmp_path, damage, words):
    d = tmp_path / "export"
    shutil.copytree(small_export, d)
    damage(d)
    with pytest.raises(ExportError, match=words) as info:
        verify(d)
    assert len(str(info.value).splitlines()) == 1


def flip_sweep(export_dir: Path, tmp: Path) -> dict[str, int]:
    """Flip every byte of every file of ``export_dir`` (all eight bits), verify each result in
    process: refused (ExportError), harmless (verified, and every file and the manifest as
    read equal to the original's) or accepted-different."""
    reference = {p.name: p.read_bytes() for p in export_dir.iterdir()}
    manifest = verify(export_dir)
    work = tmp / export_dir.name
    shutil.copytree(export_dir, work)
    counts = {"refused": 0, "harmless": 0, "accepted_different": 0}
    for name, raw in sorted(reference.items()):
        for offset in range(len(raw)):
            (work / name).write_bytes(raw[:offset] + bytes([raw[offset] ^ 0xFF]) + raw[offset + 1:])
            try:
                got = verify(work)
            except ExportError:
                counts["refused"] += 1
                continue
            same = got == manifest and all((work / n).read_bytes() == reference[n]
                                           for n in reference if n != "export.json")
            counts["harmless" if same else "accepted_different"] += 1
        (work / name).write_bytes(raw)
    return counts


@pytest.mark.slow
def test_every_byte_flip_of_an_export_is_refused_or_harmless(small_export, tmp_path, capsys):
    counts = flip_sweep(small_export, tmp_path)
    total = sum(p.stat().st_size for p in small_export.iterdir())
    with capsys.disabled():
        print(f"\nexport byte-flip sweep ({total} bytes in {len(list(small_export.iterdir()))} "
              f"files): {counts}")
    assert counts["accepted_different"] == 0, counts
    assert counts["refused"] + counts["harmless"] == total
