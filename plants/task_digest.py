"""The digest of a system's task as its module declares it: the MJCF model's bytes and every
numeric module constant (reward weights and widths, the jump sketch, initial-state and push
ranges, episode length, ...).

A run's config names the system, not these values, so without the digest a run resumed, or a
sweep trial kept, after someone edits ``W_APEX`` in plants/systems/quadruped.py would silently
mix two tasks. Every checkpoint and actor.pt carries it; ``--resume`` and the sweep refuse a
run whose task has changed since (training/run.py, reports/sweep.py).

choice: constants, not the module's source. A comment or a refactor then keeps nine hours of
sweep trials valid. A change to a formula in code is not caught: that is a code change, seen
in review, not a value someone tunes.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import re
from numbers import Number

import numpy as np

_CONSTANT = re.compile(r"[A-Z][A-Z0-9_]*$")
DIGEST_CHARS = 16


def _value(v):
    """A JSON form of a constant that counts, or None for one that does not (strings, dicts,
    callables: names and help texts, not values the task computes with)."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, Number):
        return repr(float(v)) if isinstance(v, (float, np.floating)) else int(v)
    if isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
        return {"shape": list(v.shape), "values": [repr(float(x)) for x in v.ravel()]}
    if isinstance(v, (tuple, list)) and v and all(_value(x) is not None for x in v):
        return [_value(x) for x in v]
    return None


def task_constants(system) -> dict:
    """{name: value} of the numeric constants of the module that defines ``system``."""
    from plants.systems import system_module

    module = importlib.import_module(system_module(system.name))
    out = {}
    for name in sorted(vars(module)):
        if _CONSTANT.match(name):
            v = _value(getattr(module, name))
            if v is not None:
                out[name] = v
    return out


def task_digest(system) -> str:
    """16 hex digits of sha256 over ``system``'s MJCF bytes and its module's numeric constants."""
    h = hashlib.sha256(system.mjcf_path.read_bytes())
    h.update(json.dumps(task_constants(system), sort_keys=True).encode())
    return h.hexdigest()[:DIGEST_CHARS]
