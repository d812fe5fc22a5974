"""The exported network as plain arrays: an optional input stage (observation normalisation),
Linear layers with an activation after each, and an optional output stage (action rescale and
bounds).

Every input format (a run's ``actor.pt``, a pickled ``torch.nn.Sequential``, an SB3 ``.zip``,
an rsl_rl checkpoint, a TorchScript module; export/formats/) is turned into a ``Network`` first
and checked once here: supported activations only, dimensions that chain, finite float32
weights. The C and Eigen generators and the cost report read only this.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from common.actor_file import MAX_LAYERS, MAX_WIDTH
from common.obs_normalizer import Normalize
from export.errors import ExportError

ACTIVATIONS = ("elu", "relu", "tanh", "none")
"""what may follow a Linear layer; "none" is the identity (the mean head)"""
_MODULE_ACTIVATIONS = {nn.ELU: "elu", nn.ReLU: "relu", nn.Tanh: "tanh", nn.Identity: "none"}


@dataclass(frozen=True)
class Layer:
    weight: np.ndarray
    """float32 (n_out, n_in), row-major, exactly as torch.nn.Linear.weight"""
    bias: np.ndarray
    """float32 (n_out,)"""
    activation: str
    """applied after this layer, one of ACTIVATIONS"""

    @property
    def n_in(self) -> int:
        return int(self.weight.shape[1])

    @property
    def n_out(self) -> int:
        return int(self.weight.shape[0])


@dataclass(frozen=True)
class InputStage:
    """Observation normalisation before the first layer: x' = (x - mean) * inv_std, then,
    when ``clip`` is set, clamped to [-clip, clip] (SB3 VecNormalize's clip_obs; rsl_rl's
    EmpiricalNormalization has none). ``inv_std`` is the float32 of 1 / (the library's
    denominator) computed in double: a multiply on the device, not a divide."""

    mean: np.ndarray
    """float32 (n_in,)"""
    inv_std: np.ndarray
    """float32 (n_in,)"""
    clip: float | None = None
    what: str = "normalisation"
    """where the statistics came from, for the generated comments and the report"""


@dataclass(frozen=True)
class OutputStage:
    """After the last layer (and its activation): y' = y * scale + offset, then clamped to
    [low, high] (SB3: PPO/A2C clip to the action space; SAC/TD3 rescale tanh's [-1, 1] to it)."""

    scale: np.ndarray
    """float32 (n_out,)"""
    offset: np.ndarray
    """float32 (n_out,)"""
    low: np.ndarray
    """float32 (n_out,), finite"""
    high: np.ndarray
    """float32 (n_out,), finite"""
    what: str = "action bounds"

    @property
    def affine(self) -> bool:
        """False when scale is 1 and offset 0 (a clip only)."""
        return bool((self.scale != 1.0).any() or (self.offset != 0.0).any())


@dataclass(frozen=True)
class Network:
    layers: tuple[Layer, ...]
    input_stage: InputStage | None = None
    output_stage: OutputStage | None = None

    @property
    def n_in(self) -> int:
        return self.layers[0].n_in

    @property
    def n_out(self) -> int:
        return self.layers[-1].n_out

    @property
    def hidden(self) -> list[int]:
        return [layer.n_out for layer in self.layers[:-1]]

    @property
    def sizes(self) -> list[int]:
        return [self.n_in] + [layer.n_out for layer in self.layers]

    @property
    def n_params(self) -> int:
        return sum(layer.weight.size + layer.bias.size for layer in self.layers)

    @property
    def n_stage_params(self) -> int:
        """Constants of the input and output stages (flash beside the weights)."""
        n = 0
        if self.input_stage is not None:
            n += 2 * self.n_in
        if self.output_stage is not None:
            n += 4 * self.n_out
        return n

    def to_torch(self) -> nn.Sequential:
        """The same network as a float32 torch module (weights copied bit for bit), the input
        and output stages included."""
        modules: list[nn.Module] = []
        if self.input_stage is not None:
            st = self.input_stage
            modules.append(Normalize(st.mean, st.inv_std, st.clip))
        for layer in self.layers:
            lin = nn.Linear(layer.n_in, layer.n_out)
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(layer.weight))
                lin.bias.copy_(torch.from_numpy(layer.bias))
            modules.append(lin)
            if layer.activation != "none":
                modules.append({"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}[layer.activation]())
        if self.output_stage is not None:
            modules.append(Rescale(self.output_stage))
        return nn.Sequential(*modules).float().eval()


class Rescale(nn.Module):
    """The OutputStage in torch (NaN passes through the clamp, as in the C)."""

    def __init__(self, stage: OutputStage):
        super().__init__()
        for name in ("scale", "offset", "low", "high"):
            self.register_buffer(name, torch.from_numpy(getattr(stage, name).copy()))

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        y = y * self.scale + self.offset
        return torch.minimum(torch.maximum(y, self.low), self.high)


def make_network(layers: list[tuple[object, object, str]], where: str,
                 max_width: int = MAX_WIDTH, input_stage: InputStage | None = None,
                 output_stage: OutputStage | None = None) -> Network:
    """Check and freeze (weight, bias, activation) triples and the stages; ``where`` names the
    source in errors. Shapes are checked (non-empty, within ``max_width`` units and
    ``MAX_LAYERS`` layers) before anything is converted, so an absurd network is refused
    before any work is done on it."""
    if not layers:
        raise ExportError(f"{where}: no Linear layers found")
    if len(layers) > MAX_LAYERS:
        raise ExportError(f"{where}: {len(layers)} layers, over the limit of {MAX_LAYERS}")
    out: list[Layer] = []
    for i, (w, b, act) in enumerate(layers):
        if act not in ACTIVATIONS:
            raise ExportError(f"{where}: unsupported activation {act!r} after layer {i} "
                              f"(supported: ELU, ReLU, Tanh or none)")
        _check_shape(w, b, i, where, max_width)
        w = _as_array(w, f"{where}: layer {i} weight")
        b = np.zeros(w.shape[0], np.float32) if b is None else _as_array(b, f"{where}: layer {i} bias")
        if out and out[-1].n_out != w.shape[1]:
            raise ExportError(f"{where}: dimensions do not chain: layer {i - 1} gives "
                              f"{out[-1].n_out} outputs, layer {i} takes {w.shape[1]} inputs")
        for name, arr in (("weight", w), ("bias", b)):
            if not np.isfinite(arr).all():
                raise ExportError(f"{where}: layer {i} {name} contains NaN or Inf")
        out.append(Layer(w, b, act))
    net = Network(tuple(out))
    if input_stage is not None:
        input_stage = _check_input_stage(input_stage, net.n_in, where)
    if output_stage is not None:
        output_stage = _check_output_stage(output_stage, net.n_out, where)
    return Network(net.layers, input_stage, output_stage)


def _check_input_stage(st: InputStage, n_in: int, where: str) -> InputStage:
    mean = _as_array(st.mean, f"{where}: {st.what} mean").ravel()
    inv = _as_array(st.inv_std, f"{where}: {st.what} scale").ravel()
    if mean.shape != (n_in,) or inv.shape != (n_in,):
        raise ExportError(f"{where}: {st.what} has {mean.size} means and {inv.size} scales but "
                          f"the network takes {n_in} inputs")
    if not (np.isfinite(mean).all() and np.isfinite(inv).all() and (inv > 0).all()):
        raise ExportError(f"{where}: {st.what} statistics contain NaN, Inf or a zero variance")
    if st.clip is not None and not (np.isfinite(st.clip) and st.clip > 0):
        raise ExportError(f"{where}: {st.what} clip {st.clip} is not a positive number")
    clip = None if st.clip is None else float(np.float32(st.clip))
    return InputStage(mean, inv, clip, st.what)


def _check_output_stage(st: OutputStage, n_out: int, where: str) -> OutputStage:
    arrays = [_as_array(getattr(st, n), f"{where}: {st.what} {n}").ravel()
              for n in ("scale", "offset", "low", "high")]
    if any(a.shape != (n_out,) for a in arrays):
        raise ExportError(f"{where}: {st.what} do not match the network's {n_out} outputs")
    if not all(np.isfinite(a).all() for a in arrays):
        raise ExportError(f"{where}: {st.what} are not finite (mixed finite and infinite action "
                          f"bounds are not supported)")
    if (arrays[2] > arrays[3]).any():
        raise ExportError(f"{where}: {st.what}: a low bound is above its high bound")
    return OutputStage(*arrays, what=st.what)


def _check_shape(w: object, b: object, i: int, where: str, max_width: int) -> None:
    for name, t in (("weight", w), ("bias", b)):
        if t is not None and not isinstance(t, (torch.Tensor, np.ndarray)):
            raise ExportError(f"{where}: layer {i} {name} is a {type(t).__name__}, not a tensor")
    w_shape = tuple(w.shape)
    b_shape = None if b is None else tuple(b.shape)
    if len(w_shape) != 2 or b_shape not in (None, (w_shape[0],)):
        raise ExportError(f"{where}: layer {i} has weight {w_shape} and bias {b_shape}, not "
                          f"(out, in) and (out,)")
    if min(w_shape) == 0:
        raise ExportError(f"{where}: layer {i} has {w_shape[1]} inputs and {w_shape[0]} "
                          f"outputs; a layer needs at least one of each")
    if max(w_shape) > max_width:
        raise ExportError(f"{where}: layer {i} is {w_shape[1]} -> {w_shape[0]} units, over the "
                          f"limit of {max_width} (--max-width)")


def _as_array(t: object, what: str) -> np.ndarray:
    try:
        if isinstance(t, torch.Tensor):
            t = t.detach().cpu().to(torch.float32).numpy()
        return np.ascontiguousarray(np.asarray(t, dtype=np.float32))
    except (TypeError, ValueError, RuntimeError) as exc:
        raise ExportError(f"{what} is not a float tensor ({type(exc).__name__})") from None


def from_sequential(module: nn.Module, where: str, max_width: int = MAX_WIDTH) -> Network:
    """A ``torch.nn.Sequential`` of Linear layers, each optionally followed by one activation,
    optionally led by the observation normaliser a run trained with (``common.obs_normalizer``,
    which becomes the input stage)."""
    if not isinstance(module, nn.Sequential):
        raise ExportError(f"{where}: expected a torch.nn.Sequential, got {type(module).__name__}")
    layers: list[list] = []
    stage = None
    for i, child in enumerate(module):
        kind = type(child)
        if kind is Normalize:
            if i != 0:
                raise ExportError(f"{where}: the observation normaliser is not the first module")
            stage = InputStage(child.mean.detach().numpy(), child.inv_std.detach().numpy(),
                               child.clip, what=f"running observation normalisation of training "
                                                f"(frozen, clip {child.clip})")
        elif kind is nn.Linear:
            layers.append([child.weight, child.bias, "none"])
        elif kind in _MODULE_ACTIVATIONS:
            if not layers or layers[-1][2] != "none":
                raise ExportError(f"{where}: activation {kind.__name__} not directly after a "
                                  f"Linear layer")
            if kind is nn.ELU and float(child.alpha) != 1.0:
                raise ExportError(f"{where}: unsupported ELU alpha {child.alpha} (only 1.0)")
            layers[-1][2] = _MODULE_ACTIVATIONS[kind]
        else:
            raise ExportError(f"{where}: unsupported layer {kind.__name__} "
                              f"(supported: Linear, ELU, ReLU, Tanh)")
    return make_network([tuple(layer) for layer in layers], where, max_width, input_stage=stage)
