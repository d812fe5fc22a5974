"""The bottom layer: plant definitions (plants.systems), their tasks, the augmentation math and
the batched MuJoCo environment. Imports nothing of training, export, firmware or the SIL harness.

``import plants`` registers the gymnasium environments (``tinypolicy/CartpoleSwingup-v0``) by
name only: the environment's module (MuJoCo, sympy) loads when one is made, so that importing any
part of the project (a command's --help) stays light."""
import gymnasium as _gym

ENV_ID = "tinypolicy/CartpoleSwingup-v0"

if ENV_ID not in _gym.registry:
    _gym.register(ENV_ID, entry_point="plants.gym_env:SystemEnv")
