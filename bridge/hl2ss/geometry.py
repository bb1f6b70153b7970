"""Frames of hl2ss and of our wire, and the rotations the holograms need.

hl2ss reports poses in the headset's world coordinate system (Windows.Perception): right-handed,
x right, y up, z backward. That is our ``openxr`` wire frame (SPEC section 2), so the relay
publishes gaze in ``openxr`` with no conversion, and ``H = (x, -y, -z)``.

hl2ss matrices follow DirectX's row-vector convention: ``p_world = [p, 1] @ pose``, with the
translation in the bottom row and rotation ``pose[:3, :3]`` applied as ``d @ R``.

The Unity build's RemoteUnityScene places holograms in Unity's world: left-handed, x right, y up,
z forward, the same origin as hl2ss's world (the plugin's ``UpdateCoordinateSystem``): a point
goes over as ``(x, y, -z)`` of hl2ss's frame (hl2ss's ``unity_sample_stickers.py`` negates z
the same way). Rotations are Unity quaternions ``(x, y, z, w)``.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.frames import from_paper, to_paper

HL2SS_WORLD_FRAME = "openxr"


def pose_ray_to_world(origin, direction, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A ray given in a pose's local frame, in the world (float64; direction not normalised)."""
    p = np.asarray(pose, dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64) @ p[:3, :3] + p[3, :3]
    d = np.asarray(direction, dtype=np.float64) @ p[:3, :3]
    return o, d


def world_to_wire(frame: str, v) -> tuple[float, float, float]:
    """A vector in hl2ss's world frame, in wire frame ``frame``."""
    return from_paper(frame, to_paper(HL2SS_WORLD_FRAME, (float(v[0]), float(v[1]), float(v[2]))))


def wire_to_unity(frame: str, v) -> tuple[float, float, float]:
    """A vector of a payload in wire frame ``frame``, in Unity's world (for RemoteUnityScene)."""
    return from_paper("unity", to_paper(frame, (float(v[0]), float(v[1]), float(v[2]))))


def quaternion_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """``(x, y, z, w)`` of a proper rotation matrix (columns are the rotated axes)."""
    m = np.asarray(r, dtype=np.float64)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return (x, y, z, w)


def unity_look_rotation(forward, up=(0.0, 1.0, 0.0)) -> tuple[float, float, float, float]:
    """Unity's ``Quaternion.LookRotation(forward, up)``: the rotation taking +z to ``forward``
    with +y as close to ``up`` as it can be (identity for a zero ``forward``)."""
    f = np.asarray(forward, dtype=np.float64)
    n = np.linalg.norm(f)
    if not n > 1e-12:
        return (0.0, 0.0, 0.0, 1.0)
    f = f / n
    u = np.asarray(up, dtype=np.float64)
    right = np.cross(u, f)
    if np.linalg.norm(right) < 1e-9:  # looking straight up or down: any right will do
        right = np.cross((0.0, 0.0, 1.0) if abs(f[1]) > 0.9 else (0.0, 1.0, 0.0), f)
    right /= np.linalg.norm(right)
    up2 = np.cross(f, right)
    return quaternion_from_matrix(np.column_stack([right, up2, f]))


def rotate(q, v) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q = (x, y, z, w)``."""
    x, y, z, w = q
    qv = np.array([x, y, z])
    v = np.asarray(v, dtype=np.float64)
    t = 2.0 * np.cross(qv, v)
    return v + w * t + np.cross(qv, t)
