"""``CStep``, the legged SIL's name for the one ctypes wrapper (``export.measure.cpolicy``)."""
from export.measure.cpolicy import CStep  # noqa: F401
