"""TorchScript modules whose graph is a supported MLP: what rsl_rl's ``export_policy_to_jit``
(``_TorchMLPModel``: obs_normalizer, mlp, deterministic_output), its 2.x/3.x policy exporter
(normalizer, actor) and legged_gym's ``export_policy_as_jit`` (a scripted ``nn.Sequential``)
write.

The parameters are read from the module tree: at most one EmpiricalNormalization (taken as
applied to the input; 2.x registers it after the actor), Linear layers in registration order,
each optionally followed by ELU (alpha 1), ReLU or Tanh, and pass-through modules (Identity,
rsl_rl's identity deterministic output). Any other
module is refused by name. The scripted forward is then run beside the network read from the
parameters on seeded inputs: a forward that does anything else (another order, extra
arithmetic, a slice of the output) differs and is refused, so no graph is exported by guess.
"""
from __future__ import annotations

import numpy as np
import torch

from common.actor_file import MAX_WIDTH
from export.network import ExportError, InputStage, Network, make_network

ACTIVATIONS = {"ELU": "elu", "ReLU": "relu", "Tanh": "tanh"}
PASS_THROUGH = {"Identity", "_IdentityDeterministicOutput", "Sequential", "MLP"}
NORMALIZERS = {"EmpiricalNormalization"}
CHECK_TOL = 1e-5
"""largest relative difference between the scripted forward and the network read from it"""


def is_torchscript(names: list[str]) -> bool:
    """The member names of a torch.jit.save archive: it holds the module's code (torch.save
    archives have none)."""
    return any("/code/" in n for n in names)


def network(module: torch.jit.ScriptModule, where: str, max_width: int = MAX_WIDTH) -> Network:
    layers: list[list] = []
    stage = None
    for name, child in module.named_modules():
        kind = getattr(child, "original_name", type(child).__name__)
        if name == "" or kind in PASS_THROUGH:
            continue
        if kind in NORMALIZERS:
            if stage is not None:  # registration order says nothing of where it is applied:
                raise ExportError(f"{where}: more than one normaliser ({name})")  # see below
            stage = _normalizer(child, name, where)
        elif kind == "Linear":
            layers.append([child.weight, child.bias, "none"])
        elif kind in ACTIVATIONS:
            if not layers or layers[-1][2] != "none":
                raise ExportError(f"{where}: activation {name} ({kind}) not directly after a "
                                  f"Linear layer")
            if kind == "ELU" and float(getattr(child, "alpha", 1.0)) != 1.0:
                raise ExportError(f"{where}: unsupported ELU alpha {child.alpha} (only 1.0)")
            layers[-1][2] = ACTIVATIONS[kind]
        else:
            raise ExportError(f"{where}: unsupported module {name} ({kind}) in the TorchScript "
                              f"graph (supported: EmpiricalNormalization, Linear, ELU, ReLU, Tanh)")
    net = make_network([tuple(layer) for layer in layers], where, max_width, input_stage=stage)
    _check_forward(module, net, where)
    return net


def _normalizer(child, name: str, where: str) -> InputStage:
    try:
        mean = child._mean.detach().float().numpy().ravel()
        std = child._std.detach().float().numpy().ravel()
        eps = float(child.eps)
    except (AttributeError, RuntimeError):
        raise ExportError(f"{where}: normaliser {name} lacks _mean, _std or eps") from None
    denom = (std + np.float32(eps)).astype(np.float32)
    return InputStage(mean, (1.0 / denom.astype(np.float64)).astype(np.float32), None,
                      what=f"rsl_rl EmpiricalNormalization (eps {eps:g})")


def _check_forward(module, net: Network, where: str) -> None:
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(64, net.n_in, generator=gen) * 2.0
    if net.input_stage is not None:  # inputs around the statistics the network was trained on
        st = net.input_stage
        x = x / torch.from_numpy(st.inv_std) + torch.from_numpy(st.mean)
    try:
        with torch.no_grad():
            got = module(x)
    except Exception as exc:  # a forward that does not take one (N, n_in) tensor
        raise ExportError(f"{where}: the scripted forward does not run as an MLP on a "
                          f"(N, {net.n_in}) input ({type(exc).__name__})") from None
    with torch.no_grad():
        want = net.to_torch()(x)
    if not isinstance(got, torch.Tensor) or got.shape != want.shape:
        raise ExportError(f"{where}: the scripted forward returns "
                          f"{getattr(got, 'shape', type(got).__name__)}, not the "
                          f"{tuple(want.shape)} of the Linear layers it holds")
    err = float(((got - want).abs() / want.abs().clamp(min=1.0)).max())
    if not err <= CHECK_TOL:
        raise ExportError(f"{where}: the scripted forward is not the plain MLP its parameters "
                          f"describe (relative difference {err:.3g}); not supported")
