"""Cost formulas of an MLP actor that every stage reports (training, export, reports)."""
from __future__ import annotations


def network_computations(n_in: int, hidden: list[int], n_out: int) -> int:
    """Thesis eq. 3.5 (uniform hidden width): C = n_i n_u + 2 n_u + (n_l-1)(n_u^2 + 2 n_u) + n_u n_o.

    >>> network_computations(10, [14], 1)
    182
    """
    if not hidden:
        return n_in * n_out
    if len(set(hidden)) != 1:
        raise ValueError("eq. 3.5 is defined for hidden layers of one width")
    n_u, n_l = hidden[0], len(hidden)
    return n_in * n_u + 2 * n_u + (n_l - 1) * (n_u**2 + 2 * n_u) + n_u * n_out
