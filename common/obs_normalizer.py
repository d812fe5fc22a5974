"""Empirical observation normalisation, frozen: the running mean and variance per input that
training kept (SB3's ``VecNormalize`` statistics, as rsl_rl's EmpiricalNormalization keeps
them), applied as x' = clip((x - mean) * inv_std, -clip, clip).

One definition for every stage: the actor file stores the statistics (``payload``), the
evaluations and the SIL harness run ``Normalize`` in front of the actor, and the export turns
the same ``Normalize`` into its input stage (folded into the generated C). ``inv_std`` is the
float32 of 1 / sqrt(var + epsilon) computed in double: a multiply on the device, not a divide."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

EPSILON = 1e-4
"""added to the variance: an input that never varied is scaled by 100, not by 1e4 (SB3's 1e-8),
close to rsl_rl's std + 1e-2"""
CLIP = 10.0
"""normalised inputs are clamped to +-10 (SB3 VecNormalize's clip_obs)"""


class NormalizerError(ValueError):
    """Statistics that cannot be used; the message names where they came from."""


@dataclass(frozen=True)
class ObsNormalizer:
    mean: np.ndarray
    """float64 (n_in,)"""
    var: np.ndarray
    """float64 (n_in,), >= 0"""
    count: float
    """samples the statistics were taken over (for resuming the running update)"""
    epsilon: float = EPSILON
    clip: float = CLIP

    @classmethod
    def from_running(cls, rms, epsilon: float, clip: float) -> "ObsNormalizer":
        """From an SB3 ``RunningMeanStd`` (``VecNormalize.obs_rms``)."""
        return cls(np.array(rms.mean, np.float64), np.array(rms.var, np.float64),
                   float(rms.count), float(epsilon), float(clip))

    def restore(self, rms) -> None:
        """Into an SB3 ``RunningMeanStd`` (resuming a run)."""
        rms.mean, rms.var, rms.count = self.mean.copy(), self.var.copy(), self.count

    def inv_std(self) -> np.ndarray:
        return (1.0 / np.sqrt(self.var + self.epsilon)).astype(np.float32)

    def module(self) -> "Normalize":
        return Normalize(self.mean.astype(np.float32), self.inv_std(), float(np.float32(self.clip)))

    def payload(self) -> dict:
        """Plain tensors and floats (the actor file is read with weights_only=True)."""
        return {"mean": torch.from_numpy(self.mean.copy()), "var": torch.from_numpy(self.var.copy()),
                "count": self.count, "epsilon": self.epsilon, "clip": self.clip}

    def as_json(self) -> dict:
        """For model.zip's JSON bookkeeping (float64 survives JSON's repr exactly)."""
        return {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": self.count,
                "epsilon": self.epsilon, "clip": self.clip}

    @classmethod
    def from_dict(cls, d: object, n_in: int, where: str) -> "ObsNormalizer":
        """From ``payload()`` or ``as_json()``, checked: n_in finite means, finite variances
        >= 0, positive epsilon and clip; anything else is a NormalizerError naming ``where``."""
        if not isinstance(d, dict):
            raise NormalizerError(f"{where}: observation normaliser is not a mapping")
        try:
            mean = np.asarray(d["mean"], np.float64).ravel()
            var = np.asarray(d["var"], np.float64).ravel()
            count, eps, clip = (float(d[k]) for k in ("count", "epsilon", "clip"))
        except (KeyError, TypeError, ValueError) as exc:
            raise NormalizerError(f"{where}: observation normaliser lacks or garbles "
                                  f"{exc.args[0] if isinstance(exc, KeyError) else 'a value'}") from None
        if mean.shape != (n_in,) or var.shape != (n_in,):
            raise NormalizerError(f"{where}: observation normaliser has {mean.size} means and "
                                  f"{var.size} variances but the actor takes {n_in} inputs")
        if not (np.isfinite(mean).all() and np.isfinite(var).all() and (var >= 0).all()):
            raise NormalizerError(f"{where}: observation normaliser statistics contain NaN, Inf "
                                  f"or a negative variance")
        if not all(math.isfinite(v) and v > 0 for v in (eps, clip)) or not math.isfinite(count):
            raise NormalizerError(f"{where}: observation normaliser epsilon {eps} / clip {clip} "
                                  f"/ count {count} are not positive numbers")
        return cls(mean, var, count, eps, clip)


class Normalize(nn.Module):
    """x' = (x - mean) * inv_std, clamped to +-clip when it is set: the float32 operations of
    the generated C's input stage (export/stages.py), in torch."""

    def __init__(self, mean: np.ndarray, inv_std: np.ndarray, clip: float | None):
        super().__init__()
        self.register_buffer("mean", torch.from_numpy(np.array(mean, np.float32)))
        self.register_buffer("inv_std", torch.from_numpy(np.array(inv_std, np.float32)))
        self.clip = clip

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = (x - self.mean) * self.inv_std
        return y if self.clip is None else y.clamp(-self.clip, self.clip)
