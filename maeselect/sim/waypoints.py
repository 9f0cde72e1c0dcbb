"""End-effector waypoint trajectories for the scripted experts.

An expert is a list of :class:`Waypoint` (time, position, orientation, gripper opening); the
trajectory between two waypoints interpolates position and gripper linearly and orientation by
quaternion slerp. Experts drive a mocap body along it in a mocap copy of the scene, and the
resulting joint trajectory is what the joint-controlled task replays (as ACT's scripted demos do).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Waypoint:
    """``t`` control step; ``xyz`` (3,) metres; ``quat`` (4,) wxyz; ``gripper`` in [0 closed, 1 open]."""

    t: int
    xyz: np.ndarray
    quat: np.ndarray
    gripper: float


def slerp(q0: np.ndarray, q1: np.ndarray, frac: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (wxyz) ``q0`` and ``q1``."""
    q0 = np.asarray(q0, dtype=np.float64) / np.linalg.norm(q0)
    q1 = np.asarray(q1, dtype=np.float64) / np.linalg.norm(q1)
    dot = float(np.dot(q0, q1))
    if dot < 0.0:  # take the short way round
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + frac * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - frac) * theta) * q0 + np.sin(frac * theta) * q1) / np.sin(theta)


def interpolate(waypoints: list[Waypoint], t: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Pose and gripper at step ``t``; clamped to the first/last waypoint outside their range."""
    if not waypoints:
        raise ValueError("an expert trajectory needs at least one waypoint")
    if t <= waypoints[0].t:
        w = waypoints[0]
        return np.asarray(w.xyz, float), np.asarray(w.quat, float), float(w.gripper)
    for a, b in zip(waypoints, waypoints[1:], strict=False):
        if a.t <= t <= b.t:
            frac = 0.0 if b.t == a.t else (t - a.t) / (b.t - a.t)
            xyz = (1 - frac) * np.asarray(a.xyz, float) + frac * np.asarray(b.xyz, float)
            return xyz, slerp(a.quat, b.quat, frac), float((1 - frac) * a.gripper + frac * b.gripper)
    w = waypoints[-1]
    return np.asarray(w.xyz, float), np.asarray(w.quat, float), float(w.gripper)
