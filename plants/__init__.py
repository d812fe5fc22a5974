"""The bottom layer: plant definitions (plants.systems), their tasks, the augmentation math and
the batched MuJoCo environment. Imports nothing of training, export, firmware or the SIL harness.

``import plants`` registers the gymnasium environments (``tinypolicy/CartpoleSwingup-v0``)."""
from plants.gym_env import register as _register

_register()
