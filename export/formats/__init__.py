"""Readers for the policy formats users train with, one module each, behind export/sources.py.

Each turns a file's contents into an ``export.network.Network`` (the normalisation and the
action bounds included, as its input and output stages) or raises ``ExportError`` with one
line that names the problem:

* ``sb3``: stable-baselines3 zips (PPO, A2C, SAC, TD3) and VecNormalize statistics;
* ``rsl_rl``: rsl_rl checkpoints, 1.x-3.x (``model_state_dict``, ``actor.<i>``) and 4.x/5.x
  (``actor_state_dict``, ``mlp.<i>``), with their observation normalisers;
* ``torchscript``: TorchScript modules whose graph is a supported MLP (rsl_rl's and
  legged_gym's ``export_policy_as_jit``).

A plain pickled ``torch.nn.Sequential`` is read by export/sources.py itself.
"""
