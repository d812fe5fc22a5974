"""The measuring instruments of the export: they measure the product (``export/``: checkpoint
to C) from beside it and are not part of what it writes, except the cost report, which the
export prints and saves beside the C.

report (the cost report), target (Cortex-M builds and cycle estimates), emulate (unicorn),
stack (the worst-case stack analyser), cpolicy (the ctypes wrapper of any export), stepeigen
(the Eigen step's drivers). Their commands stay at ``python -m export.bench`` (parity, cost,
latency) and ``python -m export.peers`` (the C against other generators).
"""
