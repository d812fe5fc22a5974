"""actor.pt reads back what was saved, or is refused with one line (issue 20, item 1).

The attacks of the issue (a member marked as a folder: the CRCs hold, torch skips the member and
leaves its tensor uninitialised; a compression method no reader supports), the digest catching
what torch misreads even where the zip checks would not, files from before the digest, and a
sweep that flips every byte of a tiny actor.pt."""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch

from common.actor_file import (DIGEST_KEY, ActorFileError, build_mlp, check_content,
                               load_actor, save_actor)
from tests.bad_input import flip_compression_method, mark_member_as_folder


def _tiny_actor(path: Path, sizes=(3, 2, 1)) -> Path:
    torch.manual_seed(0)
    save_actor(path, build_mlp(list(sizes), "elu"), system="cartpole", augmentation_group="both",
               activation="elu", log_std=torch.full((sizes[-1],), -0.5), extra={"env_steps": 7})
    return path


def _legacy_actor(path: Path) -> Path:
    """An actor.pt as the toolchain wrote it before the digest: the same payload without it."""
    payload = torch.load(_tiny_actor(path), weights_only=True)
    del payload[DIGEST_KEY]
    torch.save(payload, path)
    return path


def _same(a: tuple, b: tuple, ignore: tuple[str, ...] = ()) -> bool:
    """Two load_actor results hold bit-identical tensors and equal metadata (but ``ignore``)."""
    (mlp_a, meta_a), (mlp_b, meta_b) = a, b
    sa, sb = mlp_a.state_dict(), mlp_b.state_dict()
    tensors_equal = sa.keys() == sb.keys() and all(
        torch.equal(sa[k].view(torch.int32), sb[k].view(torch.int32)) for k in sa)
    plain = lambda m: {k: v for k, v in m.items() if k not in ("state_dict", "log_std", *ignore)}  # noqa: E731
    return (tensors_equal and plain(meta_a) == plain(meta_b)
            and torch.equal(meta_a["log_std"].view(torch.int32), meta_b["log_std"].view(torch.int32)))


@pytest.mark.parametrize("member", ["data/0", "data/1", "data/4", "data.pkl"])
def test_a_member_marked_as_a_folder_is_refused(member, tmp_path):
    path = _tiny_actor(tmp_path / "actor.pt")
    mark_member_as_folder(path, member)
    with pytest.raises(ActorFileError, match="is marked as a folder"):
        load_actor(path)


def test_an_unsupported_compression_method_is_refused(tmp_path):
    path = _tiny_actor(tmp_path / "actor.pt")
    flip_compression_method(path, "data/0")
    with pytest.raises(ActorFileError, match="compression method 1"):
        load_actor(path)


@pytest.mark.parametrize("make", [_tiny_actor, _legacy_actor], ids=["digest", "legacy"])
def test_what_torch_misreads_is_caught_after_the_zip_checks(make, tmp_path):
    """Behind the zip checks: torch reads the folder-marked member as garbage (or zeros), and
    the digest (or, for a file from before it, the storages against the zip's members) says so."""
    path = make(tmp_path / "actor.pt")
    check_content(path, torch.load(path, weights_only=True))  # intact: accepted
    mark_member_as_folder(path, "data/0")
    payload = torch.load(path, weights_only=True)
    assert not torch.equal(payload["state_dict"]["0.weight"],
                           load_actor(make(tmp_path / "fresh.pt"))[0].state_dict()["0.weight"])
    with pytest.raises(ActorFileError, match="digest" if make is _tiny_actor else "before"):
        check_content(path, payload)


def test_a_digest_that_does_not_match_is_refused(tmp_path):
    path = _tiny_actor(tmp_path / "actor.pt")
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["0.bias"][0] += 1.0  # re-saved with a changed weight, old digest kept
    torch.save(payload, path)
    with pytest.raises(ActorFileError, match="contents differ from the digest written at save"):
        load_actor(path)


def test_a_file_from_before_the_digest_is_read(tmp_path):
    """Accepted: its tensors are, byte for byte, the CRC-checked members of its own zip."""
    assert _same(load_actor(_legacy_actor(tmp_path / "old.pt")),
                 load_actor(_tiny_actor(tmp_path / "new.pt")), ignore=(DIGEST_KEY,))


def test_the_digest_does_not_depend_on_the_file_name(tmp_path):
    """torch names the archive inside the zip after the file: the digest is over the contents."""
    a, b = _tiny_actor(tmp_path / "a.pt"), _tiny_actor(tmp_path / "bb.pt")
    assert a.read_bytes() != b.read_bytes()
    assert (torch.load(a, weights_only=True)[DIGEST_KEY]
            == torch.load(b, weights_only=True)[DIGEST_KEY])


def flip_sweep(path: Path, tmp: Path) -> dict[str, int]:
    """Flip every byte of ``path`` (all eight bits) and load each result in process: counts of
    refused (ActorFileError), harmless (identical tensors and metadata) and accepted-different."""
    reference = load_actor(path)
    raw = path.read_bytes()
    flipped = tmp / path.name
    counts = {"refused": 0, "harmless": 0, "accepted_different": 0}
    for offset in range(len(raw)):
        flipped.write_bytes(raw[:offset] + bytes([raw[offset] ^ 0xFF]) + raw[offset + 1:])
        try:
            got = load_actor(flipped)
        except ActorFileError:
            counts["refused"] += 1
            continue
        counts["harmless" if _same(got, reference) else "accepted_different"] += 1
    return counts


@pytest.mark.slow
@pytest.mark.parametrize("make", [_tiny_actor, _legacy_actor], ids=["digest", "legacy"])
def test_every_byte_flip_is_refused_or_harmless(make, tmp_path, capsys):
    path = make(tmp_path / "actor.pt")
    (tmp_path / "flip").mkdir()
    counts = flip_sweep(path, tmp_path / "flip")
    with capsys.disabled():
        print(f"\nactor.pt byte-flip sweep ({make.__name__}, {path.stat().st_size} bytes): {counts}")
    assert counts["accepted_different"] == 0, counts
    assert counts["refused"] > counts["harmless"] > 0, counts


def test_a_run_from_the_toolchain_has_the_digest(tmp_path):
    from training.untrained_run import make_actor_run

    run = make_actor_run(tmp_path / "r", "cartpole", hidden=(4,))
    payload = torch.load(run / "actor.pt", weights_only=True)
    assert isinstance(payload[DIGEST_KEY], str) and len(payload[DIGEST_KEY]) == 64
    shutil.rmtree(run)


def test_storages_of_a_folder_marked_member_do_not_match(tmp_path):
    """The check the SB3 zip's policy.pth gets (export.sources) where no digest was written."""
    from common.actor_file import storages_match

    path = tmp_path / "state.pt"
    torch.save({"w": torch.arange(6.0), "b": torch.ones(3)}, path)
    assert storages_match(path, torch.load(path, weights_only=True).values())
    mark_member_as_folder(path, "data/0")
    assert not storages_match(path, torch.load(path, weights_only=True).values())


def test_the_digest_covers_the_normalisers_statistics_by_their_bytes(tmp_path):
    """A change in the last bit of one normaliser mean (which a tensor's rounded repr would not
    show) no longer matches the digest written at save."""
    import numpy as np

    from common.obs_normalizer import ObsNormalizer

    path = tmp_path / "actor.pt"
    torch.manual_seed(0)
    norm = ObsNormalizer(np.array([0.1, -2.0, 3.0]), np.array([1.0, 0.5, 2.0]), 100.0)
    save_actor(path, build_mlp([3, 2, 1], "elu"), system="cartpole", augmentation_group="both",
               activation="elu", log_std=torch.full((1,), -0.5), obs_normalizer=norm)
    load_actor(path)
    payload = torch.load(path, weights_only=True)
    mean = payload["obs_normalizer"]["mean"]
    mean[0] = float(np.nextafter(mean[0].item(), 1.0))
    torch.save(payload, path)
    with pytest.raises(ActorFileError, match="contents differ from the digest written at save"):
        load_actor(path)


def test_a_file_from_before_the_digest_with_a_normaliser_is_read(tmp_path):
    """A normalised run's actor.pt written before the digest (the issue-23 branch wrote them):
    the normaliser's statistics are data members of their own, read and matched like the
    weights, not taken for damage."""
    import numpy as np

    from common.obs_normalizer import ObsNormalizer

    path = tmp_path / "actor.pt"
    norm = ObsNormalizer(np.array([0.1, -2.0, 3.0]), np.array([1.0, 0.5, 2.0]), 100.0)
    save_actor(path, build_mlp([3, 2, 1], "elu"), system="cartpole", augmentation_group="both",
               activation="elu", log_std=torch.full((1,), -0.5), obs_normalizer=norm)
    payload = torch.load(path, weights_only=True)
    del payload[DIGEST_KEY]
    torch.save(payload, path)
    mlp, meta = load_actor(path)
    assert "obs_normalizer" in meta and len(mlp) == 4  # Normalize, Linear, ELU, Linear
