"""Plants, their tasks and the batched MuJoCo environment (and, in sim.sil, the SIL harness)."""
from sim.gym_env import register as _register

_register()
