"""What an int8 export adds to the float one (``python -m export RUN --quantize int8``).

The network is calibrated on the run's own plant (``export.calibration``) and quantised
(``export.quantize``); its C replaces the float network's in ``<p>.c`` behind the same
``<p>_infer`` (``export.cgen_int8``), so the step, the controller and the firmware are the
float export's. The references the export checks itself against become the integer ones:

- the network's self-test vectors expect ``QuantizedNetwork.forward``, bit for bit;
- a step's vectors (measured states through the augmentations or the controller) expect the
  deployable policy with ``Int8Reference`` in place of the float network. The C computes the
  augmentations in float32 where the reference computes them in double, so an input within a
  hair of a rounding tie could round the other way: the step's vectors are taken only where
  every network input is at least ``TIE_MARGIN`` of an int8 step away from a tie
  (``QuantizedNetwork.input_map.tie_margin``).
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from export.calibration import rollout_observations
from export.errors import ExportError
from export.network import Network
from export.quantize import QuantizedNetwork, calibrate, quantize
from plants.system import System

TIE_MARGIN = 1e-3
"""int8 steps between a step vector's network input and a rounding tie: float32 against double
in the augmentations differs by ~1e-7 relative, some 1e-5 of a step"""
CALIBRATION_TICKS = 256
"""ticks per calibration episode (a quadruped's jump and landing, 4 s of a cartpole's swing-up)"""


class Int8Reference(nn.Module):
    """The integer reference as a torch module (float32 in and out), so that every reference
    written around a network module (the deployable policy, a controller's step) runs it."""

    def __init__(self, q: QuantizedNetwork):
        super().__init__()
        self.q = q

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.q.forward(x.detach().to(torch.float32).numpy())
        return torch.as_tensor(y, dtype=x.dtype)


def quantize_for(system: System | None, group: str | None, net: Network,
                 episodes: int) -> tuple[QuantizedNetwork, dict]:
    """The int8 network of ``net`` calibrated on ``episodes`` seeded rollouts of its system,
    and what export.json records of it."""
    if system is None or group is None:
        raise ExportError("--quantize int8 calibrates on rollouts of the policy's own plant: "
                          "give the system (--system) of a network that is not a run")
    if episodes < 1:
        raise ExportError(f"--calibration-episodes must be at least 1 (got {episodes})")
    samples = rollout_observations(system, group, net, episodes, CALIBRATION_TICKS, seed=0)
    q = quantize(net, calibrate(net, samples))
    return q, {"scheme": "int8, TFLite: per-channel symmetric weights, int32 accumulators, "
                         "Q31 requantisation, activation lookup tables",
               "calibration": {"episodes": episodes, "ticks": CALIBRATION_TICKS,
                               "samples": int(len(samples)), "seed": 0},
               "lut_max_error": [round(e, 6) for e in q.lut_errors()],
               "table_bytes": q.table_bytes()}


def far_from_ties(q: QuantizedNetwork, network_inputs: np.ndarray, n: int) -> np.ndarray:
    """Indices of the first ``n`` rows whose every input is TIE_MARGIN away from a tie."""
    keep = np.flatnonzero(q.input_map.tie_margin(network_inputs) >= TIE_MARGIN)
    if len(keep) < n:
        raise ExportError(f"only {len(keep)} of {len(network_inputs)} candidate test vectors are "
                          f"clear of an int8 rounding tie; {n} are needed")
    return keep[:n]
