"""Conversions between Pinocchio and MuJoCo state conventions for a free-flyer robot.

=============  ==========================================  ==============================
quantity       Pinocchio                                   MuJoCo
=============  ==========================================  ==============================
base quat      ``q[3:7] = (x, y, z, w)``                   ``qpos[3:7] = (w, x, y, z)``
base lin. vel  ``v[0:3]`` in the base frame                ``qvel[0:3]`` in the world frame
base ang. vel  ``v[3:6]`` in the base frame                ``qvel[3:6]`` in the base frame
joints         same order, same values                     same order, same values
=============  ==========================================  ==============================
"""

from __future__ import annotations

import numpy as np


def quat_wxyz_to_matrix(quat: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def pin_to_mj_qpos(q: np.ndarray) -> np.ndarray:
    """Pinocchio ``q`` (nq,) -> MuJoCo ``qpos`` (nq,)."""
    q = np.asarray(q, dtype=float)
    out = q.copy()
    out[3], out[4:7] = q[6], q[3:6]
    return out


def mj_to_pin_qpos(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo ``qpos`` (nq,) -> Pinocchio ``q`` (nq,)."""
    qpos = np.asarray(qpos, dtype=float)
    out = qpos.copy()
    out[3:6], out[6] = qpos[4:7], qpos[3]
    return out


def pin_to_mj_qvel(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Pinocchio ``v`` (nv,) at configuration ``q`` -> MuJoCo ``qvel`` (nv,)."""
    v = np.asarray(v, dtype=float)
    out = v.copy()
    out[0:3] = quat_wxyz_to_matrix(pin_to_mj_qpos(q)[3:7]) @ v[0:3]
    return out


def mj_to_pin_qvel(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """MuJoCo ``qvel`` (nv,) at ``qpos`` -> Pinocchio ``v`` (nv,)."""
    qvel = np.asarray(qvel, dtype=float)
    out = qvel.copy()
    out[0:3] = quat_wxyz_to_matrix(qpos[3:7]).T @ qvel[0:3]
    return out
