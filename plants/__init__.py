"""The bottom layer: plant definitions (plants.systems), their tasks, the augmentation math and
the batched MuJoCo environment. Imports nothing of training, export, firmware or the SIL harness.

``import plants`` registers the gymnasium environments (``tinypolicy/System-v0`` for any system,
one id per built-in system; plants.gym_env) by name only: the environment's module (MuJoCo,
sympy) loads when one is made, so that importing any part of the project (a command's --help)
stays light."""
import pkgutil as _pkgutil
from pathlib import Path as _Path

import gymnasium as _gym

ENV_ID = "tinypolicy/System-v0"
"""any system, named by the ``system`` keyword"""
CARTPOLE_ID = "tinypolicy/CartpoleSwingup-v0"
"""the cartpole's task by its thesis name"""


def builtin_ids() -> dict[str, str]:
    """gymnasium id -> built-in system name (the modules of plants/systems, found without
    importing them).

    >>> builtin_ids()["tinypolicy/Cartpole-v0"], builtin_ids()["tinypolicy/Quadruped-v0"]
    ('cartpole', 'quadruped')
    """
    folder = str(_Path(__file__).with_name("systems"))
    names = sorted(m.name for m in _pkgutil.iter_modules([folder]) if not m.name.startswith("_"))
    return {**{f"tinypolicy/{n.title().replace('_', '')}-v0": n for n in names},
            CARTPOLE_ID: "cartpole"}


def _register() -> None:
    entry = "plants.gym_env:SystemEnv"
    if ENV_ID not in _gym.registry:
        _gym.register(ENV_ID, entry_point=entry)
    for env_id, name in builtin_ids().items():
        if env_id not in _gym.registry:
            _gym.register(env_id, entry_point=entry, kwargs={"system": name})


_register()
