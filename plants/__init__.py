"""The bottom layer: plant definitions (plants.systems), their tasks, the augmentation math and
the batched MuJoCo environment. Imports nothing of training, export, firmware or the SIL harness.

``import plants`` registers the gymnasium environments (``tinypolicy/System-v0`` for any system,
one id per built-in system; plants.gym_env)."""
from plants.gym_env import register as _register

_register()
