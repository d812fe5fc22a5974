"""The exported network as plain arrays: Linear layers with an activation after each.

Every input format (a run's ``actor.pt``, a pickled ``torch.nn.Sequential``, an SB3 ``.zip``,
an rsl_rl state dict) is turned into a ``Network`` first and checked once here: supported
activations only, dimensions that chain, finite float32 weights. The C and Eigen generators and
the cost report read only this.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from common.actor_file import MAX_LAYERS, MAX_WIDTH
from common.cli import UserError

ACTIVATIONS = ("elu", "relu", "tanh", "none")
"""what may follow a Linear layer; "none" is the identity (the mean head)"""
_MODULE_ACTIVATIONS = {nn.ELU: "elu", nn.ReLU: "relu", nn.Tanh: "tanh", nn.Identity: "none"}


class ExportError(UserError, ValueError):
    """A problem with the export's input; the message is one line that names it."""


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
class Network:
    layers: tuple[Layer, ...]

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

    def to_torch(self) -> nn.Sequential:
        """The same network as a float32 torch module (weights copied bit for bit)."""
        modules: list[nn.Module] = []
        for layer in self.layers:
            lin = nn.Linear(layer.n_in, layer.n_out)
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(layer.weight))
                lin.bias.copy_(torch.from_numpy(layer.bias))
            modules.append(lin)
            if layer.activation != "none":
                modules.append({"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}[layer.activation]())
        return nn.Sequential(*modules).float().eval()


def make_network(layers: list[tuple[object, object, str]], where: str,
                 max_width: int = MAX_WIDTH) -> Network:
    """Check and freeze (weight, bias, activation) triples; ``where`` names the source in errors.
    Shapes are checked (non-empty, within ``max_width`` units and ``MAX_LAYERS`` layers) before
    anything is converted, so an absurd network is refused before any work is done on it."""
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
    return Network(tuple(out))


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
    """A ``torch.nn.Sequential`` of Linear layers, each optionally followed by one activation."""
    if not isinstance(module, nn.Sequential):
        raise ExportError(f"{where}: expected a torch.nn.Sequential, got {type(module).__name__}")
    layers: list[list] = []
    for child in module:
        kind = type(child)
        if kind is nn.Linear:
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
    return make_network([tuple(layer) for layer in layers], where, max_width)
