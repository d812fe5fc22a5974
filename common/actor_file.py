"""The actor alone, as the run writes it (``actor.pt``): a plain torch.nn.Sequential of
Linear layers with the activation between them (the deterministic mean head last), plus what
is needed to rebuild the observation it expects.

Reading trusts nothing in the file: the zip's CRCs and structure are checked, it is unpickled
with ``weights_only=True``, what torch read is checked against the digest written at save
(``content_sha256``: a reader bug or a flip that the CRCs miss is caught), and the declared
sizes and every tensor's shape are checked against a size limit before a network is allocated.

A file written before the digest existed is accepted only when every tensor torch read is, byte
for byte, the CRC-checked ``data/N`` member that Python's own zip reader returns: the gap the
digest closes (torch's reader skipping a member, issue 20) is then provably not there, and no
run a user trained before is refused for its age."""
from __future__ import annotations

import hashlib
import json
import re
import zipfile
import zlib
from pathlib import Path

from common.atomic import atomic_path
from common.cli import UserError

ACTOR_FORMAT = "tinypolicy.actor"
ACTOR_VERSION = 1
ACTIVATION_NAMES = ("elu", "relu", "tanh")
MAX_WIDTH = 1024
"""default limit on the width of any layer (inputs and outputs included); the export's
``--max-width`` raises it. A 10,000-unit layer takes minutes to generate and emulate."""
MAX_LAYERS = 16
"""limit on the number of Linear layers"""
DIGEST_KEY = "content_sha256"
"""payload key of the digest written at save (``content_digest``)"""
TENSOR_KEYS = ("state_dict", "log_std")
"""payload entries that hold tensors; everything else is metadata"""
_MSDOS_DIRECTORY = 0x10
"""the MS-DOS "directory" bit of a zip entry's external attributes: torch's reader skips such a
member and leaves its tensor uninitialised"""
_STORAGE_MEMBER = re.compile(r"[^/]+/data/\d+")
"""a tensor storage's member in a torch.save zip: ``<archive>/data/<key>``"""


class ActorFileError(UserError, ValueError):
    """An actor file that cannot be used, with a message naming the problem."""


def activations() -> dict:
    from torch import nn

    return {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


def check_sizes(sizes: object, where: str, max_width: int = MAX_WIDTH) -> list[int]:
    """Layer widths (inputs first) as positive ints within the limits, else ActorFileError;
    cheap, so it runs before anything is allocated.

    >>> try: check_sizes([10, 300000000, 1], "a.pt")
    ... except ActorFileError as exc: print(exc)
    a.pt: layer width 300000000 over the limit of 1024 (sizes [10, 300000000, 1])
    """
    if not isinstance(sizes, (list, tuple)) or not 2 <= len(sizes) <= MAX_LAYERS + 1:
        raise ActorFileError(f"{where}: sizes must be a list of 2 to {MAX_LAYERS + 1} layer "
                             f"widths, got {sizes!r:.80}")
    for n in sizes:
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise ActorFileError(f"{where}: layer widths must be positive integers, got "
                                 f"{list(sizes)!r:.80}")
        if n > max_width:
            raise ActorFileError(f"{where}: layer width {n} over the limit of {max_width} "
                                 f"(sizes {list(sizes)})")
    return list(sizes)


def build_mlp(sizes: list[int], activation: str):
    """Linear layers of ``sizes`` (inputs first) with ``activation`` between them, none last."""
    from torch import nn

    layers: list = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(activations()[activation]())
    return nn.Sequential(*layers)


def _expected_shapes(sizes: list[int]) -> dict[str, tuple[int, ...]]:
    """state_dict keys of ``build_mlp(sizes)`` (Linear at every other index) and their shapes."""
    out = {}
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        out[f"{2 * i}.weight"] = (n_out, n_in)
        out[f"{2 * i}.bias"] = (n_out,)
    return out


def _tensor_bytes(t) -> bytes:
    """A tensor's values as bytes, in the host's order (little-endian on every supported host)."""
    import torch

    return t.detach().cpu().contiguous().view(torch.uint8).numpy().tobytes()


def _canonical(obj):
    """``obj`` with every tensor inside it (the observation normaliser's statistics) replaced by
    its dtype, shape and the sha256 of its values: a tensor's repr rounds, its bytes do not."""
    import torch

    if isinstance(obj, torch.Tensor):
        return {"tensor": str(obj.dtype), "shape": list(obj.shape),
                "sha256": hashlib.sha256(_tensor_bytes(obj)).hexdigest()}
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    return obj


def _nested_tensors(obj) -> list:
    """Every tensor inside ``obj`` (dicts and lists walked)."""
    import torch

    if isinstance(obj, torch.Tensor):
        return [obj]
    if isinstance(obj, dict):
        return [t for v in obj.values() for t in _nested_tensors(v)]
    if isinstance(obj, (list, tuple)):
        return [t for v in obj for t in _nested_tensors(v)]
    return []


def content_digest(payload: dict) -> str:
    """sha256 over the payload's canonical bytes: the metadata as sorted JSON, then each tensor
    (sorted by name) as name, dtype, shape and values; the zip's layout plays no part, so the
    same actor always has the same digest. ValueError when the payload is not an actor's shape.

    >>> import torch; from torch import nn
    >>> a = {"system": "s", "state_dict": {"0.weight": torch.ones(2, 3)}, "log_std": torch.zeros(2)}
    >>> content_digest(a) == content_digest({**a, "log_std": torch.zeros(2)})
    True
    >>> content_digest(a) == content_digest({**a, "log_std": torch.tensor([0.0, -0.0])})
    False
    """
    import torch

    h = hashlib.sha256()
    meta = {k: v for k, v in payload.items() if k not in TENSOR_KEYS and k != DIGEST_KEY}
    h.update(json.dumps(_canonical(meta), sort_keys=True, default=repr).encode())
    state = payload.get("state_dict")
    if not isinstance(state, dict):
        raise ValueError("state_dict is not a dict")
    named = sorted(state.items()) + [("log_std", payload.get("log_std"))]
    for name, t in named:
        if not isinstance(name, str) or not isinstance(t, torch.Tensor):
            raise ValueError(f"{name!r:.40} is not a named tensor")
        h.update(f"\0{name}\0{t.dtype}\0{tuple(t.shape)}\0".encode())
        h.update(_tensor_bytes(t))
    return h.hexdigest()


def save_actor(path: Path, mlp, *, system: str, augmentation_group: str,
               activation: str, log_std, scale_reading: str = "spec",
               extra: dict | None = None, obs_normalizer=None) -> None:
    """Write atomically: a reader never sees half a file. ``scale_reading`` names the system's
    reading of its augmentation scales (plants.systems.scale_readings); ``obs_normalizer``: the
    ``common.obs_normalizer.ObsNormalizer`` the actor was trained behind, if any."""
    import torch
    from torch import nn

    linears = [m for m in mlp if isinstance(m, nn.Linear)]
    payload = {
        "format": ACTOR_FORMAT,
        "version": ACTOR_VERSION,
        "system": system,
        "augmentation_group": augmentation_group,
        "scale_reading": scale_reading,
        "activation": activation,
        "sizes": [linears[0].in_features] + [m.out_features for m in linears],
        "state_dict": {k: v.detach().cpu().clone() for k, v in mlp.state_dict().items()},
        "log_std": log_std.detach().cpu().clone(),
        "extra": extra or {},
    }
    if obs_normalizer is not None:
        payload["obs_normalizer"] = obs_normalizer.payload()
    payload[DIGEST_KEY] = content_digest(payload)
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def check_zip(file, what: str = "torch file", where: str | None = None) -> None:
    """Every member's CRC: torch reads a flipped byte without noticing. ``file``: a path or a
    file object (``where`` then names it in the message)."""
    where = where or str(file)
    try:
        with zipfile.ZipFile(file) as zf:
            for info in zf.infolist():  # what torch's reader misreads without a word
                if info.external_attr & _MSDOS_DIRECTORY or info.filename.endswith("/"):
                    raise ActorFileError(f"{where}: corrupt {what}: member {info.filename} is "
                                         f"marked as a folder")
                if info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED):
                    raise ActorFileError(f"{where}: corrupt {what}: member {info.filename} has "
                                         f"compression method {info.compress_type}, not one a "
                                         f"torch or SB3 file uses")
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError, RuntimeError,
            zlib.error) as exc:
        if isinstance(exc, ActorFileError):
            raise
        raise ActorFileError(f"{where}: not a readable {what} (truncated or not a zip: "
                             f"{type(exc).__name__})") from None
    if bad is not None:
        raise ActorFileError(f"{where}: corrupt {what}: member {bad} fails its CRC check")


def storages_match(file, tensors) -> bool:
    """Whether the storages of ``tensors`` (as torch read them from the zip ``file``) are, byte
    for byte, the zip's ``data/N`` members as Python's zip reader returns them (CRC-checked):
    one storage per member, none missing, none left over (empty ones hold no values)."""
    with zipfile.ZipFile(file) as zf:
        members = sorted(zf.read(i) for i in zf.infolist()
                         if _STORAGE_MEMBER.fullmatch(i.filename) and i.file_size)
    storages = {}
    for t in tensors:
        s = t.untyped_storage()
        if s.nbytes():
            storages[s.data_ptr()] = _tensor_bytes(t.new_empty(0).set_(s).view(-1))
    return sorted(storages.values()) == members


def check_storages(file, tensors, where: str) -> None:
    """ActorFileError unless ``storages_match`` (a torch zip without a digest of its own)."""
    if not storages_match(file, tensors):
        raise ActorFileError(f"{where}: its tensors as read differ from the file's data "
                             f"members: the file is damaged")


def check_content(path: Path, payload: dict) -> None:
    """What torch read is what was saved: the digest written at save, or (a file from before
    the digest) the storages against the zip's own members; ActorFileError otherwise."""
    import torch

    if DIGEST_KEY in payload:
        try:
            same = content_digest(payload) == payload[DIGEST_KEY]
        except ValueError:
            same = False
        if not same:
            raise ActorFileError(f"{path}: contents differ from the digest written at save "
                                 f"({DIGEST_KEY}): the file is damaged; restore or retrain it")
        return
    state = payload.get("state_dict")
    tensors = [t for t in (state.values() if isinstance(state, dict) else ())] + \
        [payload.get("log_std")]
    # every other tensor the file holds has a data member too (a normaliser's statistics)
    tensors += _nested_tensors({k: v for k, v in payload.items() if k not in TENSOR_KEYS})
    if not all(isinstance(t, torch.Tensor) for t in tensors) or not storages_match(path, tensors):
        raise ActorFileError(f"{path}: written before actor digests, and its tensors as read "
                             f"differ from the file's data members: the file is damaged")


def load_actor(path: Path, max_width: int = MAX_WIDTH) -> tuple[object, dict]:
    """(mlp, metadata); any problem is an ActorFileError naming the file and the problem. An
    actor trained behind an observation normaliser comes with it frozen as the Sequential's
    first module (``common.obs_normalizer.Normalize``): mlp(raw observation) is the action."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise ActorFileError(f"{path}: no such actor file")
    check_zip(path, "actor file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or hostile files
        raise ActorFileError(f"{path}: not a readable torch file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != ACTOR_FORMAT:
        raise ActorFileError(f"{path}: not a {ACTOR_FORMAT} file")
    if payload.get("version") != ACTOR_VERSION:
        raise ActorFileError(f"{path}: actor format version {payload.get('version')!r:.40}, "
                             f"this toolchain reads {ACTOR_VERSION}; re-save it with this version")
    if payload.get("activation") not in ACTIVATION_NAMES:
        raise ActorFileError(f"{path}: unsupported activation {payload.get('activation')!r:.40}")
    payload.setdefault("scale_reading", "spec")  # files written before readings were selectable
    for key in ("system", "augmentation_group", "scale_reading"):
        if not isinstance(payload.get(key), str):
            raise ActorFileError(f"{path}: {key} must be a name, got {payload.get(key)!r:.40}")
    sizes = check_sizes(payload.get("sizes"), str(path), max_width)
    state = payload.get("state_dict")
    if not isinstance(state, dict):
        raise ActorFileError(f"{path}: state_dict is not a dict")
    expected = _expected_shapes(sizes)
    if set(state) != set(expected):
        raise ActorFileError(f"{path}: state_dict keys {sorted(state)[:6]} do not match the "
                             f"declared sizes {sizes}")
    for name, shape in expected.items():
        t = state[name]
        if not isinstance(t, torch.Tensor) or not t.is_floating_point():
            raise ActorFileError(f"{path}: {name} is not a float tensor")
        if tuple(t.shape) != shape:
            raise ActorFileError(f"{path}: {name} has shape {tuple(t.shape)}, the declared "
                                 f"sizes {sizes} need {shape}")
        if not torch.isfinite(t).all():
            raise ActorFileError(f"{path}: non-finite values in {name}")
    log_std = payload.get("log_std")
    if not isinstance(log_std, torch.Tensor) or tuple(log_std.shape) != (sizes[-1],):
        raise ActorFileError(f"{path}: log_std is not a tensor of {sizes[-1]} values")
    if not isinstance(payload.get("extra", {}), dict):
        raise ActorFileError(f"{path}: extra is not a dict")
    check_content(path, payload)  # last: the checks above name what is wrong more precisely
    mlp = build_mlp(sizes, payload["activation"])
    mlp.load_state_dict({k: v.float() for k, v in state.items()})
    if "obs_normalizer" in payload:
        from torch import nn

        from common.obs_normalizer import NormalizerError, ObsNormalizer

        try:
            norm = ObsNormalizer.from_dict(payload["obs_normalizer"], sizes[0], str(path))
        except NormalizerError as exc:
            raise ActorFileError(str(exc)) from None
        mlp = nn.Sequential(norm.module(), *mlp)
    return mlp, payload
