"""The actor alone, as the run writes it (``actor.pt``): a plain torch.nn.Sequential of
Linear layers with the activation between them (the deterministic mean head last), plus what
is needed to rebuild the observation it expects.

Reading trusts nothing in the file: the zip's CRCs are checked, it is unpickled with
``weights_only=True``, and the declared sizes and every tensor's shape are checked against a
size limit before a network is allocated."""
from __future__ import annotations

import zipfile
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
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def check_zip(file, what: str = "torch file", where: str | None = None) -> None:
    """Every member's CRC: torch reads a flipped byte without noticing. ``file``: a path or a
    file object (``where`` then names it in the message)."""
    where = where or str(file)
    try:
        with zipfile.ZipFile(file) as zf:
            bad = zf.testzip()
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as exc:
        raise ActorFileError(f"{where}: not a readable {what} (truncated or not a zip: "
                             f"{type(exc).__name__})") from None
    if bad is not None:
        raise ActorFileError(f"{where}: corrupt {what}: member {bad} fails its CRC check")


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
