"""stable-baselines3: the deterministic actor of a PPO, A2C, SAC or TD3 zip, its action bounds,
and VecNormalize statistics, read without importing SB3 and without running pickled code.

What ``model.predict(obs, deterministic=True)`` computes, per algorithm (SB3 2.x):

* PPO/A2C (``ActorCriticPolicy``): ``mlp_extractor.policy_net`` then ``action_net`` (the
  Gaussian mean), then ``np.clip`` to the action space's [low, high];
* SAC: ``actor.latent_pi`` then ``actor.mu``, through tanh (the squashed Gaussian's mode), then
  ``unscale_action``: low + (a + 1) / 2 * (high - low);
* TD3 (and DDPG): ``actor.mu`` (its last module is Tanh), then ``unscale_action``.

The zip's ``data`` JSON stores the spaces only as cloudpickle; ``_safe_unpickle`` reads those
(and ``VecNormalize.save``'s pickle) with every SB3/gymnasium class replaced by an inert
stand-in that keeps its state, numpy arrays rebuilt, and anything else refused.
"""
from __future__ import annotations

import base64
import io
import pickle
import re

import numpy as np

from common.actor_file import MAX_WIDTH
from export.network import ExportError, InputStage, Network, OutputStage, make_network

_ACTIVATION = re.compile(r"torch\.nn\.modules\.activation\.(\w+)")
_NUMPY = {("numpy", "dtype"), ("numpy", "ndarray"),
          ("numpy._core.numeric", "_frombuffer"), ("numpy.core.numeric", "_frombuffer"),
          ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "_reconstruct"),
          ("numpy._core.multiarray", "scalar"), ("numpy.core.multiarray", "scalar"),
          ("builtins", "slice"), ("collections", "OrderedDict")}
_STUBBED = ("stable_baselines3.", "gymnasium.", "gym.", "numpy.random")


class _Stub:
    """An SB3/gymnasium object as plain data: the pickle's state, none of the class's code."""

    def __init__(self, *args, **kwargs):
        self.args, self.state = args, {}

    def __setstate__(self, state):
        if (isinstance(state, tuple) and len(state) == 2
                and all(isinstance(s, (dict, type(None))) for s in state)):
            state = {**(state[0] or {}), **(state[1] or {})}  # (__dict__, __slots__ values)
        self.state = state


class _Unpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _NUMPY:
            return super().find_class(module, name)
        if module.startswith(_STUBBED):
            return type(name, (_Stub,), {"module": module})
        raise pickle.UnpicklingError(f"refusing to load {module}.{name}")


def is_pickle(head: bytes) -> bool:
    """A pickle of protocol 2 or later starts with PROTO (0x80) and its version."""
    return len(head) == 2 and head[0] == 0x80 and 2 <= head[1] <= 5


def _safe_unpickle(raw: bytes):
    return _Unpickler(io.BytesIO(raw)).load()


def _serialized(data: dict, key: str):
    entry = data.get(key)
    if not isinstance(entry, dict) or ":serialized:" not in entry:
        return None
    return _safe_unpickle(base64.b64decode(entry[":serialized:"]))


# -- which algorithm, which activation ---------------------------------------------------------
def algorithm(data: dict, state: dict) -> str:
    """ppo-like (on-policy ActorCriticPolicy), sac or td3, from the policy.pth keys."""
    if "action_net.weight" in state:
        return "on-policy"
    if "actor.mu.weight" in state and any(k.startswith("actor.latent_pi.") for k in state):
        return "sac"
    if any(k.startswith("actor.latent_pi.") for k in state):
        raise ExportError("SAC with gSDE (use_sde=True: a Hardtanh-clipped mean) is not "
                          "supported; export a SAC trained without use_sde")
    if any(re.fullmatch(r"actor\.mu\.\d+\.weight", k) for k in state):
        return "td3"
    cls = data.get("policy_class")
    module = str(cls.get("__module__", "unknown policy") if isinstance(cls, dict)
                 else "unknown policy")
    raise ExportError(f"no actor found in policy.pth of {module}: supported are PPO/A2C "
                      f"(action_net), SAC (actor.latent_pi + actor.mu) and TD3/DDPG (actor.mu) "
                      f"MlpPolicy actors")


def _activation(data: dict, algo: str, given: str | None) -> str:
    if given is not None:
        return given
    kwargs = data.get("policy_kwargs")
    kwargs = kwargs if isinstance(kwargs, dict) else {}
    if str(kwargs.get("squash_output", "False")) == "True":
        raise ExportError("policy_kwargs squash_output=True (PPO/A2C with gSDE squashing) is "
                          "not supported")
    found = _ACTIVATION.search(str(kwargs.get("activation_fn", "")))
    if found:
        return found.group(1).lower()
    return "tanh" if algo == "on-policy" else "relu"  # SB3's defaults


def _sequential(state: dict, prefix: str, activation: str) -> list[tuple]:
    """Linear layers ``prefix<i>.weight`` in index order, ``activation`` after each."""
    indices = sorted({int(k[len(prefix):].split(".")[0]) for k in state
                      if re.fullmatch(re.escape(prefix) + r"\d+\.weight", k)})
    return [(state[f"{prefix}{i}.weight"], state.get(f"{prefix}{i}.bias"), activation)
            for i in indices]


# -- action bounds -----------------------------------------------------------------------------
def action_bounds(data: dict, where: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(low, high) of a Box action space, None when the zip stores none we can read."""
    try:
        space = _serialized(data, "action_space")
    except Exception as exc:  # a foreign or damaged pickle: name it, do not guess bounds
        raise ExportError(f"{where}: cannot read the action space ({exc})") from None
    if space is None:
        return None
    if type(space).__name__ != "Box":
        raise ExportError(f"{where}: action space {type(space).__name__} is not a Box; only "
                          f"continuous actions are supported")
    low = np.asarray(space.state.get("low"), np.float32).ravel()
    high = np.asarray(space.state.get("high"), np.float32).ravel()
    return low, high


def _output_stage(bounds, algo: str, n_out: int, where: str) -> OutputStage | None:
    if bounds is None:
        if algo == "on-policy":
            return None  # predict() clips to bounds we cannot read; nothing to apply
        raise ExportError(f"{where}: no readable action space, needed to rescale the "
                          f"{algo.upper()} action")
    low, high = bounds
    if low.shape != (n_out,) or high.shape != (n_out,):
        raise ExportError(f"{where}: action space has shape {low.shape} but the actor gives "
                          f"{n_out} actions")
    finite = np.isfinite(low) & np.isfinite(high)
    if algo == "on-policy" and not finite.any():
        return None  # np.clip to +-inf changes nothing
    if not finite.all():
        raise ExportError(f"{where}: action space mixes finite and infinite bounds "
                          f"(low {low}, high {high}); not supported")
    if algo == "on-policy":
        return OutputStage(np.ones(n_out, np.float32), np.zeros(n_out, np.float32), low, high,
                           what="action bounds (np.clip in predict)")
    lo64, hi64 = low.astype(np.float64), high.astype(np.float64)
    return OutputStage((0.5 * (hi64 - lo64)).astype(np.float32),
                       (0.5 * (hi64 + lo64)).astype(np.float32), low, high,
                       what="action rescale from tanh's [-1, 1] (unscale_action)")


# -- the actor ---------------------------------------------------------------------------------
def network(data: dict, state: dict, where: str, activation: str | None = None,
            input_stage: InputStage | None = None, max_width: int = MAX_WIDTH) -> Network:
    if not isinstance(data, dict) or not isinstance(state, dict):
        raise ExportError(f"{where}: not an SB3 zip (data or policy.pth is not a mapping)")
    state = {k: v for k, v in state.items() if isinstance(k, str)}
    try:
        algo = algorithm(data, state)
    except ExportError as exc:
        raise ExportError(f"{where}: {exc}") from None
    act = _activation(data, algo, activation)
    if algo == "on-policy":
        layers = _sequential(state, "mlp_extractor.policy_net.", act)
        layers.append((state["action_net.weight"], state.get("action_net.bias"), "none"))
    elif algo == "sac":
        layers = _sequential(state, "actor.latent_pi.", act)
        layers.append((state["actor.mu.weight"], state.get("actor.mu.bias"), "tanh"))
    else:
        layers = _sequential(state, "actor.mu.", act)
        layers[-1] = (*layers[-1][:2], "tanh")  # TD3's actor ends in nn.Tanh
    n_out = int(layers[-1][0].shape[0])
    stage = _output_stage(action_bounds(data, where), algo, n_out, where)
    return make_network(layers, where, max_width, input_stage=input_stage, output_stage=stage)


def trained_with_vec_normalize(data: dict, state: dict) -> bool | None:
    """Whether the zip's own data shows a VecNormalize wrapper during training; None when it
    cannot tell. On-policy (PPO/A2C): SB3 keeps the unnormalised last observation only under
    the wrapper, so it is None without it (after learn(); a zip saved before any learn() shows
    nothing). Off-policy (SAC/TD3) keeps one in both cases (without the wrapper, the previous
    step's observation), so the zip cannot tell: None (the README warns)."""
    if not isinstance(state, dict) or "action_net.weight" not in state:
        return None
    return isinstance(data, dict) and isinstance(data.get("_last_original_obs"), dict)


# -- VecNormalize ------------------------------------------------------------------------------
def vec_normalize_stage(raw: bytes, where: str) -> InputStage | None:
    """The observation half of a ``VecNormalize.save`` pickle: (obs - mean) / sqrt(var +
    epsilon), clipped to +-clip_obs; None when it was saved with norm_obs=False. Reward
    statistics only matter for training and are ignored."""
    try:
        obj = _safe_unpickle(raw)
    except Exception as exc:  # truncated, not a pickle, or a class we refuse
        raise ExportError(f"{where}: not a readable VecNormalize file ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''})") from None
    st = getattr(obj, "state", None)
    if type(obj).__name__ != "VecNormalize" or not isinstance(st, dict):
        raise ExportError(f"{where}: holds {type(obj).__name__}, not a saved VecNormalize")
    if not st.get("norm_obs", True):
        return None
    rms = st.get("obs_rms")
    if isinstance(rms, dict) or not hasattr(rms, "state"):
        raise ExportError(f"{where}: observation statistics per key (a Dict observation space) "
                          f"are not supported")
    mean = np.asarray(rms.state["mean"], np.float64).ravel()
    var = np.asarray(rms.state["var"], np.float64).ravel()
    eps = float(st.get("epsilon", 1e-8))
    inv = 1.0 / np.sqrt(var + eps)
    return InputStage(mean.astype(np.float32), inv.astype(np.float32),
                      float(st.get("clip_obs", 10.0)),
                      what=f"VecNormalize (epsilon {eps:g}, clip_obs {st.get('clip_obs', 10.0):g})")
