"""Legged-robot math, derived symbolically from a MuJoCo model: forward kinematics of a site in
the base frame, its Jacobian, and the static ground-reaction-force estimate from joint torques.

The expressions are read off the compiled model (body offsets, body orientations, hinge axes), so
the augmentations and MuJoCo cannot disagree about the robot's geometry; the tests check them
against ``site_xpos`` and ``mj_jacSite``. They are sympy expressions, rendered like every other
augmentation (``plants.augment``): numpy/torch for training, C for the firmware.
"""
from __future__ import annotations

from typing import Sequence

import mujoco
import numpy as np
import sympy

_EXACT_DIGITS = 17


def _num(x: float) -> sympy.Expr:
    """A model constant as an exact-enough sympy number (0 and 1 stay symbolic integers)."""
    if abs(x) < 1e-15:
        return sympy.Integer(0)
    if abs(x - round(x)) < 1e-15:
        return sympy.Integer(int(round(x)))
    return sympy.Float(x, _EXACT_DIGITS)


def _quat_matrix(q: np.ndarray) -> sympy.Matrix:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(q, dtype=np.float64))
    return sympy.Matrix(3, 3, [_num(v) for v in m])


def _axis_rotation(axis: np.ndarray, angle: sympy.Symbol) -> sympy.Matrix:
    """Rodrigues' rotation about a unit axis by a symbolic angle."""
    k = sympy.Matrix([_num(v) for v in axis])
    kx = sympy.Matrix([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    c, s = sympy.cos(angle), sympy.sin(angle)
    return sympy.eye(3) * c + kx * s + (k * k.T) * (1 - c)


def site_position(model: mujoco.MjModel, site: str, base: str,
                  joint_symbols: dict[str, sympy.Symbol]) -> sympy.Matrix:
    """Position (3x1) of ``site`` in the frame of body ``base``, as a function of the hinge
    joints between them (``joint_symbols``: joint name -> its angle symbol).

    Only hinge joints may lie on the chain; each must be named in ``joint_symbols``."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    base_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, base)
    if sid < 0 or base_id < 0:
        raise ValueError(f"no site {site!r} or body {base!r} in the model")
    p = sympy.Matrix([_num(v) for v in model.site_pos[sid]])
    body = int(model.site_bodyid[sid])
    while body != base_id:
        if body == 0:
            raise ValueError(f"site {site!r} is not below body {base!r}")
        for j in range(model.body_jntadr[body], model.body_jntadr[body] + model.body_jntnum[body]):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            if model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE or name not in joint_symbols:
                raise ValueError(f"joint {name!r} on the chain of {site!r} is not a named hinge")
            anchor = sympy.Matrix([_num(v) for v in model.jnt_pos[j]])
            p = anchor + _axis_rotation(model.jnt_axis[j], joint_symbols[name]) * (p - anchor)
        offset = sympy.Matrix([_num(v) for v in model.body_pos[body]])
        p = offset + _quat_matrix(model.body_quat[body]) * p
        body = int(model.body_parentid[body])
    return p


def jacobian(position: sympy.Matrix, joints: Sequence[sympy.Symbol]) -> sympy.Matrix:
    """d position / d joints (3 x len(joints))."""
    return position.jacobian(list(joints))


GRF_REGULARISATION = 1e-8
"""added to det(J)^2 (m^6) in the force estimate, so that a stretched leg (det J -> 0) gives a
large, finite value instead of inf; det(J)^2 of a Mini Cheetah leg in its stance is ~1e-5"""


def static_force_sq(jac: sympy.Matrix, torques: Sequence[sympy.Symbol],
                    f_max: float | None = None) -> sympy.Expr:
    """||F||^2 of the foot force that balances the joint torques statically: tau = -J^T F, so
    F = -J^-T tau = -adj(J)^T tau / det J. This is what firmware can compute from the motors'
    torque replies (the robot has no force plates); it neglects the legs' own inertia and gravity,
    and in the air it reads the torques that hold the leg as a force.

    With ``f_max`` (N) the estimate saturates smoothly: ||F||^2 f_max^2 / (f_max^2 + ||F||^2),
    written as one fraction, f_max^2 |adj^T tau|^2 / (f_max^2 (det^2 + eps) + |adj^T tau|^2), so
    that it is below f_max^2 for every joint angle and torque, a stretched leg (det J -> 0)
    included, where the plain estimate reaches 1e6 N^2 and more. A force well below f_max reads
    almost unchanged (within (F / f_max)^2 relative)."""
    tau = sympy.Matrix(list(torques))
    num = jac.adjugate().T * tau
    det = jac.det()
    num_sq = (num.T * num)[0, 0]
    if f_max is None:
        return num_sq / (det**2 + GRF_REGULARISATION)
    f2 = _num(f_max**2)
    return f2 * num_sq / (f2 * (det**2 + GRF_REGULARISATION) + num_sq)
