"""``CStep``, the legged SIL's name for the one ctypes wrapper (``export.cpolicy``)."""
from export.cpolicy import CStep  # noqa: F401
