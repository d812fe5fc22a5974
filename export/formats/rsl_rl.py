"""rsl_rl checkpoints, as its ``OnPolicyRunner.save`` writes them, and bare actor state dicts.

Two key layouts (facts from rsl_rl's source, checked against rsl-rl-lib 5.5.2 in the tests):

* 1.x-3.x: ``{"model_state_dict": ActorCritic.state_dict(), ...}`` with the actor an
  ``nn.Sequential`` at ``actor.<i>.weight/bias`` (rsl_rl's MLP keeps Linear modules at those
  indices), the noise as ``std`` or ``log_std``; the observation normaliser, when used, as
  ``actor_obs_normalizer._mean/_var/_std/count`` (3.x) or a separate ``obs_norm_state_dict``
  (2.x, the runner's ``empirical_normalization``).
* 4.x/5.x: ``{"actor_state_dict": MLPModel.state_dict(), "critic_state_dict": ...}`` with
  ``mlp.<i>.weight/bias``, ``obs_normalizer._mean/...`` and the Gaussian's
  ``distribution.std_param`` or ``distribution.log_std_param``.

The deterministic action is the MLP output on (obs - _mean) / (_std + eps), eps = 1e-2
(EmpiricalNormalization's default; it is not saved). The activation is not saved either: no
release's checkpoint holds a config or module types (state dicts only, the activations have
no parameters; ``infos`` is whatever the caller passed). Isaac Lab, rsl_rl's main user, writes
the runner config beside the checkpoints as ``params/agent.yaml`` (``policy.activation`` for
1.x-3.x, ``actor.activation`` for 4.x/5.x): that is the one signal there is
(``saved_activation``); without it the activation is rsl_rl's default, ELU, and said so.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from common.actor_file import MAX_WIDTH
from export.network import ExportError, InputStage, Network, make_network

NORMALIZER_EPS = 1e-2
"""EmpiricalNormalization(eps=1e-2) in every rsl_rl release"""
DEFAULT_ACTIVATION = "elu"
"""MLP(activation="elu") and every ActorCritic / MLPModel default"""
SAVED_CONFIG = Path("params") / "agent.yaml"
"""where Isaac Lab's train.py dumps the runner config, beside the model_<iter>.pt files"""
SUPPORTED_ACTIVATIONS = ("elu", "relu", "tanh")


def saved_activation(checkpoint: Path) -> tuple[str, Path] | None:
    """(the actor's activation, the file that says so) from the runner config saved beside the
    checkpoint, or None when there is none or it names no actor activation. Read as YAML data
    only (python/tuple tags as lists, any other python tag as nothing: no object is built)."""
    import yaml

    class _DataOnly(yaml.SafeLoader):
        pass

    _DataOnly.add_constructor("tag:yaml.org,2002:python/tuple",
                              lambda loader, node: loader.construct_sequence(node))
    _DataOnly.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: None)
    cfg_path = Path(checkpoint).parent / SAVED_CONFIG
    if not cfg_path.is_file():
        return None
    try:
        cfg = yaml.load(cfg_path.read_text(), Loader=_DataOnly)  # noqa: S506 (data only)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ExportError(f"{cfg_path}: the runner config beside the checkpoint is not readable "
                          f"YAML ({type(exc).__name__}); fix or move it") from None
    for block in ("actor", "policy"):  # 4.x/5.x, then 1.x-3.x
        section = cfg.get(block) if isinstance(cfg, dict) else None
        if isinstance(section, dict) and isinstance(section.get("activation"), str):
            return section["activation"].lower(), cfg_path
    return None


def resolve_activation(checkpoint: Path, given: str | None) -> tuple[str, str]:
    """(activation, what says so) for an rsl_rl checkpoint: ``given`` (--activation) unless the
    saved config contradicts it, else the saved config's, else rsl_rl's default."""
    saved = saved_activation(checkpoint)
    if saved is not None:
        name, cfg_path = saved
        if given is not None and given != name:
            raise ExportError(f"{checkpoint}: --activation {given} contradicts {cfg_path} (actor "
                              f"activation {name}); drop --activation or correct the file")
        if name not in SUPPORTED_ACTIVATIONS:
            raise ExportError(f"{cfg_path}: actor activation {name!r} is not supported (only "
                              f"{', '.join(SUPPORTED_ACTIVATIONS)})")
        return name, f"from {cfg_path}"
    if given is not None:
        return given, "given by --activation (the checkpoint does not record it)"
    return DEFAULT_ACTIVATION, (f"assumed: rsl_rl's default; the checkpoint does not record it "
                                f"and no {SAVED_CONFIG} is beside it: pass --activation if the "
                                f"actor used another")


def _layers(state: dict, prefix: str, activation: str) -> list[tuple]:
    pat = re.compile(re.escape(prefix) + r"(\d+)\.weight")
    indices = sorted(int(m.group(1)) for k in state
                     if isinstance(k, str) and (m := pat.fullmatch(k)))
    return [(state[f"{prefix}{i}.weight"], state.get(f"{prefix}{i}.bias"),
             activation if n < len(indices) - 1 else "none") for n, i in enumerate(indices)]


def _normalizer(stats: dict, prefix: str, where: str, eps: float) -> InputStage | None:
    if f"{prefix}_mean" not in stats:
        return None
    try:
        mean = stats[f"{prefix}_mean"].detach().cpu().float().numpy().ravel()
        std = stats[f"{prefix}_std"].detach().cpu().float().numpy().ravel()
    except (KeyError, AttributeError):
        raise ExportError(f"{where}: observation normaliser {prefix}* lacks _mean or "
                          f"_std") from None
    denom = (std + np.float32(eps)).astype(np.float32)  # float32, as torch adds it
    return InputStage(mean, (1.0 / denom.astype(np.float64)).astype(np.float32), None,
                      what=f"rsl_rl EmpiricalNormalization (eps {eps:g})")


def network(payload: object, where: str, activation: str = DEFAULT_ACTIVATION,
            eps: float = NORMALIZER_EPS, max_width: int = MAX_WIDTH) -> Network:
    if not isinstance(payload, dict):
        raise ExportError(f"{where}: not an rsl_rl checkpoint or state dict")
    if isinstance(payload.get("actor_state_dict"), dict):  # 4.x / 5.x
        return _new_layout(payload["actor_state_dict"], where, activation, eps, max_width)
    state = payload.get("model_state_dict", payload)
    if not isinstance(state, dict):
        raise ExportError(f"{where}: not an rsl_rl checkpoint or state dict")
    state = {k: v for k, v in state.items() if isinstance(k, str)}
    if any(re.fullmatch(r"mlp\.\d+\.weight", k) for k in state):  # a bare 4.x/5.x actor
        return _new_layout(state, where, activation, eps, max_width)
    layers = _layers(state, "actor.", activation)
    if not layers:
        raise ExportError(f"{where}: no actor.<i>.weight (1.x-3.x) or actor_state_dict / "
                          f"mlp.<i>.weight (4.x/5.x) entries: not an rsl_rl actor")
    stage = _normalizer(state, "actor_obs_normalizer.", where, eps)
    if stage is None and isinstance(payload.get("obs_norm_state_dict"), dict):
        stage = _normalizer(payload["obs_norm_state_dict"], "", where, eps)
    if stage is None and any("normalizer" in k for k in state if k.startswith("actor")):
        raise ExportError(f"{where}: unrecognised actor normaliser keys")
    net = make_network(layers, where, max_width, input_stage=stage)  # layers checked first
    if "model_state_dict" in payload and not ({"std", "log_std"} & set(state)):
        raise ExportError(f"{where}: no std or log_std: a state-dependent std (the actor "
                          f"outputs mean and std) is not supported")
    return net


def _new_layout(state: dict, where: str, activation: str, eps: float, max_width: int) -> Network:
    state = {k: v for k, v in state.items() if isinstance(k, str)}
    layers = _layers(state, "mlp.", activation)
    if not layers:
        raise ExportError(f"{where}: actor_state_dict has no mlp.<i>.weight entries")
    dist = {k for k in state if k.startswith("distribution.")}
    if dist and not dist & {"distribution.std_param", "distribution.log_std_param"}:
        raise ExportError(f"{where}: distribution {sorted(dist)} is not a Gaussian with a "
                          f"state-independent std (heteroscedastic and Beta outputs are not "
                          f"supported)")
    if not dist:
        raise ExportError(f"{where}: no distribution.std_param / log_std_param: cannot tell the "
                          f"mean from a heteroscedastic or Beta output; not supported")
    return make_network(layers, where, max_width,
                        input_stage=_normalizer(state, "obs_normalizer.", where, eps))
