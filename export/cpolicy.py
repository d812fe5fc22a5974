"""``CPolicy``, by its old path: the one ctypes wrapper is ``export.measure.cpolicy``."""
from export.measure.cpolicy import CPolicy  # noqa: F401
