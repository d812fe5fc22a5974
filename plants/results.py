"""What an evaluation over many episodes yields: success rates judged at time-out (terminated
episodes fail), shared by the learned policies' and the reference controller's evaluations."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class EvalResult:
    episodes: int
    terminated: int
    rates: dict[str, float]
    """success rate per metric of the system, the headline metric first"""
    mean_return: float
    errors: dict[str, float] = field(default_factory=dict)
    """mean of each error metric over the episodes where it is defined (NaN where none is)"""
    summary: dict[str, float] = field(default_factory=dict)
    """the system's statistics over the whole evaluation (``summary_metrics``)"""

    @property
    def success(self) -> float:
        return next(iter(self.rates.values()))

    def table(self) -> str:
        rows = [f"| {name} | {rate * 100:.1f}% |" for name, rate in self.rates.items()]
        rows.append(f"| terminated | {self.terminated / self.episodes * 100:.1f}% |")
        rows += [f"| {name} (mean) | {value:.4g} |" for name, value in self.errors.items()]
        rows += [f"| {name} | {value:.4g} |" for name, value in self.summary.items()]
        return "\n".join(["| metric | rate |", "|---|---|", *rows])
