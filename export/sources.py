"""Read what users export: a training run, or a foreign actor (plain torch module, TorchScript,
SB3 ``.zip`` with optional VecNormalize statistics, rsl_rl checkpoint; the format readers are
in export/formats/). Each reader returns a ``Source``: the checked ``Network`` plus what the
report and the banner need (file sizes, SHA-256, system and augmentation group when known).
"""
from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
from torch import nn

from common.actor_file import MAX_WIDTH
from export.formats import rsl_rl, sb3, torchscript
from export.network import ExportError, Network, from_sequential


@dataclass(frozen=True)
class Source:
    name: str
    """export name, the run directory's or the file's stem"""
    network: Network
    checkpoint: Path
    """the file the weights came from (for a run: its training checkpoint)"""
    checkpoint_sha256: str
    checkpoint_bytes: int
    actor_bytes: int
    """the actor alone: its state dict as torch.save writes it"""
    system: str | None = None
    augmentation_group: str | None = None
    scale_reading: str | None = None
    """the system's reading of its augmentation scales (None: the declared ones)"""
    kind: str = "run"
    """run | torch-module | torchscript | sb3-zip | rsl-rl"""
    extra_files: dict[str, str] = field(default_factory=dict)
    """other files that fed the export, name -> sha256 (for the banner)"""
    activation: str | None = None
    """the hidden activation where the file does not hold it (rsl_rl), and ``activation_from``:
    what says so (recorded in export.json, printed by the CLI)"""
    activation_from: str | None = None


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def actor_bytes(network: Network) -> int:
    buf = io.BytesIO()
    torch.save(network.to_torch().state_dict(), buf)
    return len(buf.getvalue())


def _source(name, network, checkpoint: Path, **kw) -> Source:
    return Source(name=name, network=network, checkpoint=checkpoint,
                  checkpoint_sha256=sha256(checkpoint), checkpoint_bytes=checkpoint.stat().st_size,
                  actor_bytes=actor_bytes(network), **kw)


def _need_file(path: Path, what: str) -> Path:
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: no such {what}")
    return path


def _check_crc(file, where: str, what: str) -> None:
    """A zip's CRCs (torch.save writes zips; torch.load reads a flipped byte without noticing).
    ``file`` is a path or a file object; a file that is not a zip is left to its reader."""
    from common.actor_file import ActorFileError, check_zip

    if not zipfile.is_zipfile(file):
        return
    try:
        check_zip(file, what, where)
    except ActorFileError as exc:
        raise ExportError(str(exc)) from None


def _check_storages(file, state: dict, where: str) -> None:
    """The tensors torch read are the zip's CRC-checked members (common.actor_file)."""
    from common.actor_file import ActorFileError, check_storages

    try:
        check_storages(file, [t for t in state.values() if isinstance(t, torch.Tensor)], where)
    except ActorFileError as exc:
        raise ExportError(str(exc)) from None


# -- a training run ---------------------------------------------------------------------------
def load_run(run_dir: Path, max_width: int = MAX_WIDTH) -> Source:
    """``runs/<name>/``: ``config.json`` plus ``actor.pt`` (or, lacking it, ``model.zip``)."""
    from common.actor_file import ActorFileError, load_actor

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: no such run directory")
    config_path = run_dir / "config.json"
    try:
        config = json.loads(config_path.read_text())
    except FileNotFoundError:
        raise ExportError(f"{run_dir}: no config.json (is this a run directory?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExportError(f"{config_path}: not valid JSON ({exc.__class__.__name__})") from None
    if not isinstance(config, dict):
        raise ExportError(f"{config_path}: not a JSON object")
    actor_path, model_path = run_dir / "actor.pt", run_dir / "model.zip"
    if actor_path.is_file():
        try:
            mlp, meta = load_actor(actor_path, max_width)
        except ActorFileError as exc:
            raise ExportError(str(exc)) from None
        network = from_sequential(mlp, str(actor_path), max_width)
        system, group, reading = meta["system"], meta["augmentation_group"], meta["scale_reading"]
        if config.get("obs_normalization") and network.input_stage is None:
            raise ExportError(f"{actor_path}: the run normalises observations (config.json) but "
                              f"the actor holds no statistics: the C would be fed raw "
                              f"observations; re-save it from the run's checkpoint")
    elif model_path.is_file():
        if config.get("obs_normalization"):
            raise ExportError(f"{run_dir}: no actor.pt, and the run normalises observations: "
                              f"model.zip alone would give the C without its input stage; "
                              f"resume the run briefly to write actor.pt")
        network = load_sb3_zip(model_path, max_width=max_width).network
        system, group = config.get("system"), config.get("augmentation_group")
        reading = config.get("scale_reading", "spec")
    else:
        raise ExportError(f"{run_dir}: no checkpoint (neither actor.pt nor model.zip)")
    for key, value in (("system", system), ("augmentation_group", group),
                       ("scale_reading", reading)):
        if config.get(key) not in (None, value):
            raise ExportError(f"{run_dir}: config.json says {key}={config.get(key)!r} but the "
                              f"actor says {value!r}")
    checkpoint = model_path if model_path.is_file() else actor_path
    extra = {p.name: sha256(p) for p in (actor_path, config_path) if p.is_file()}
    return _source(run_dir.name, network, checkpoint, system=system, augmentation_group=group,
                   scale_reading=reading, kind="run", extra_files=extra)


# -- a plain torch.nn.Sequential --------------------------------------------------------------
_SAFE_MODULES = [nn.Sequential, nn.Linear, nn.ELU, nn.ReLU, nn.Tanh, nn.Identity]


def load_torch_module(path: Path, name: str | None = None, max_width: int = MAX_WIDTH) -> Source:
    """``torch.save(module)`` of a Sequential; unpickled with only the supported classes allowed,
    so a file holding any other class is refused without running its code. A TorchScript
    archive goes to ``load_torchscript``."""
    path = _need_file(path, "torch module file")
    if _is_torchscript(path):
        return load_torchscript(path, name, max_width)
    _check_crc(path, str(path), "torch file")
    try:
        with torch.serialization.safe_globals(_SAFE_MODULES + [set]):
            module = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or foreign pickles
        msg = str(exc)
        found = re.search(r"Unsupported global: GLOBAL ([\w.]+)", msg)
        if found:
            raise ExportError(f"{path}: unsupported layer or object {found.group(1)} "
                              f"(supported: Linear, ELU, ReLU, Tanh in a Sequential)") from None
        raise ExportError(f"{path}: not a readable torch file ({type(exc).__name__})") from None
    if isinstance(module, dict):
        raise ExportError(f"{path}: holds a state dict, not a module; use --rsl-rl for "
                          f"actor state dicts or save the module itself")
    try:
        network = from_sequential(module, str(path), max_width)
    except ExportError:
        raise
    except Exception as exc:  # allowed classes, hostile contents (attributes of other types)
        raise ExportError(f"{path}: not a usable torch.nn.Sequential ({type(exc).__name__})") from None
    return _source(name or path.stem, network, path, kind="torch-module")


# -- TorchScript -----------------------------------------------------------------------------
def _is_torchscript(path: Path) -> bool:
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except (zipfile.BadZipFile, OSError):
        return False
    return torchscript.is_torchscript(names)


def load_torchscript(path: Path, name: str | None = None, max_width: int = MAX_WIDTH) -> Source:
    """A ``torch.jit.save``'d module whose graph is a supported MLP
    (export/formats/torchscript.py)."""
    path = _need_file(path, "TorchScript file")
    try:
        module = torch.jit.load(str(path), map_location="cpu")
    except Exception as exc:  # torch raises many types for corrupt archives
        raise ExportError(f"{path}: not a readable TorchScript file "
                          f"({type(exc).__name__})") from None
    network = torchscript.network(module.eval(), str(path), max_width)
    return _source(name or path.stem, network, path, kind="torchscript")


# -- stable-baselines3 ------------------------------------------------------------------------
def load_sb3_zip(path: Path, name: str | None = None, activation: str | None = None,
                 vec_normalize: Path | None = None, max_width: int = MAX_WIDTH) -> Source:
    """The deterministic actor of an SB3 PPO/A2C/SAC/TD3 ``MlpPolicy`` zip with its action bounds
    (export/formats/sb3.py), read without importing SB3; ``vec_normalize``: the
    ``VecNormalize.save`` file whose observation statistics become the input stage."""
    path = _need_file(path, "SB3 zip file")
    if sb3.is_pickle(path.read_bytes()[:2]):
        raise ExportError(f"{path}: a pickle, not an SB3 zip: a VecNormalize.save file goes with "
                          f"--vec-normalize, beside the model's zip in --sb3-zip")
    _check_crc(path, str(path), "SB3 zip")
    try:
        with zipfile.ZipFile(path) as zf:
            data = json.loads(zf.read("data"))
            pth = zf.read("policy.pth")
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, RuntimeError) as exc:
        raise ExportError(f"{path}: not a readable SB3 zip ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    _check_crc(io.BytesIO(pth), f"{path}:policy.pth", "policy.pth")
    try:
        state = torch.load(io.BytesIO(pth), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or hostile pickles
        raise ExportError(f"{path}: policy.pth is not a readable torch state dict "
                          f"({type(exc).__name__}; only plain tensors are loaded)") from None
    if not isinstance(data, dict) or not isinstance(state, dict):
        raise ExportError(f"{path}: not an SB3 zip (data or policy.pth is not a mapping)")
    _check_storages(io.BytesIO(pth), state, f"{path}:policy.pth")
    stage, extra = None, {}
    if vec_normalize is not None:
        vn = _need_file(vec_normalize, "VecNormalize file")
        stage = sb3.vec_normalize_stage(vn.read_bytes(), str(vn))
        extra[vn.name] = sha256(vn)
    elif sb3.trained_with_vec_normalize(data, state):
        raise ExportError(f"{path}: was trained with VecNormalize (the zip keeps unnormalised "
                          f"observations); pass its statistics with --vec-normalize FILE, or the "
                          f"C would be fed raw observations")
    network = sb3.network(data, state, str(path), activation, stage, max_width)
    return _source(name or path.stem, network, path, kind="sb3-zip", extra_files=extra)


# -- rsl_rl -----------------------------------------------------------------------------------
def load_rsl_rl(path: Path, name: str | None = None, activation: str | None = None,
                max_width: int = MAX_WIDTH) -> Source:
    """An rsl_rl checkpoint as its runner saves it (1.x-5.x, both key layouts, the observation
    normaliser folded in; export/formats/rsl_rl.py), a bare actor state dict, or its TorchScript
    export. The checkpoint does not record the activation: ``activation`` (--activation), or the
    runner config Isaac Lab saves beside it, or rsl_rl's default ELU
    (``rsl_rl.resolve_activation``; a config that contradicts ``activation`` is refused)."""
    path = _need_file(path, "rsl_rl checkpoint")
    if _is_torchscript(path):  # export_policy_to_jit's policy.pt: its modules say
        source = load_torchscript(path, name, max_width)
        hidden = sorted({layer.activation for layer in source.network.layers[:-1]})
        if activation is not None and hidden and hidden != [activation]:
            raise ExportError(f"{path}: --activation {activation} contradicts the TorchScript "
                              f"file's modules ({', '.join(hidden)})")
        return replace(source, activation=", ".join(hidden) or None,
                       activation_from="from the TorchScript file's modules")
    _check_crc(path, str(path), "torch file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt files
        raise ExportError(f"{path}: not a readable torch file ({type(exc).__name__})") from None
    activation, said_by = rsl_rl.resolve_activation(path, activation)
    network = rsl_rl.network(payload, str(path), activation, max_width=max_width)
    return _source(name or path.stem, network, path, kind="rsl-rl", activation=activation,
                   activation_from=said_by)
