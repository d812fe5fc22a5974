"""The actor alone, as the run writes it (``actor.pt``): a plain torch.nn.Sequential of
Linear layers with the activation between them (the deterministic mean head last), plus what
is needed to rebuild the observation it expects. Loaded with ``weights_only=True``."""
from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

ACTOR_FORMAT = "tinypolicy.actor"
ACTOR_VERSION = 1
ACTIVATIONS = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


class ActorFileError(ValueError):
    """An actor file that cannot be used, with a message naming the problem."""


def build_mlp(sizes: list[int], activation: str) -> nn.Sequential:
    """Linear layers of ``sizes`` (inputs first) with ``activation`` between them, none last."""
    layers: list[nn.Module] = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(n_in, n_out))
        if i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def save_actor(path: Path, mlp: nn.Sequential, *, system: str, augmentation_group: str,
               activation: str, log_std: torch.Tensor, scale_reading: str = "spec",
               extra: dict | None = None) -> None:
    """Write atomically: a reader never sees half a file. ``scale_reading`` names the system's
    reading of its augmentation scales (plants.systems.scale_readings)."""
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
    tmp = path.with_name(path.name + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_actor(path: Path) -> tuple[nn.Sequential, dict]:
    """(mlp, metadata); any problem is an ActorFileError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise ActorFileError(f"{path}: no such actor file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files
        raise ActorFileError(f"{path}: not a readable torch file ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != ACTOR_FORMAT:
        raise ActorFileError(f"{path}: not a {ACTOR_FORMAT} file")
    if payload.get("version") != ACTOR_VERSION:
        raise ActorFileError(f"{path}: actor format version {payload.get('version')}, "
                             f"this toolchain reads {ACTOR_VERSION}; re-save it with this version")
    if payload.get("activation") not in ACTIVATIONS:
        raise ActorFileError(f"{path}: unsupported activation {payload.get('activation')!r}")
    payload.setdefault("scale_reading", "spec")  # files written before readings were selectable
    mlp = build_mlp(list(payload["sizes"]), payload["activation"])
    try:
        mlp.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise ActorFileError(f"{path}: weights do not match the declared sizes "
                             f"{payload['sizes']}: {str(exc).splitlines()[0]}") from None
    for name, t in payload["state_dict"].items():
        if not torch.isfinite(t).all():
            raise ActorFileError(f"{path}: non-finite values in {name}")
    return mlp, payload
