"""Smooth hand-held-like camera paths around a room's free centre, looking across it at the furniture."""

from __future__ import annotations

import numpy as np
import torch

from semmap.data.synthetic.layout import Room
from semmap.geometry.se3 import look_at


def camera_path(room: Room, num_frames: int, rng: np.random.Generator, step: float = 0.03) -> torch.Tensor:
    """(N,4,4) camera-to-world poses; the camera moves ~step metres per frame along an ellipse arc."""
    a, b = room.free_radii
    mean_radius = float(np.sqrt(a * b))
    arc = step * num_frames / mean_radius
    theta0 = rng.uniform(0, 2 * np.pi)
    direction = 1.0 if rng.random() < 0.5 else -1.0
    height = rng.uniform(1.3, 1.6)
    phases = rng.uniform(0, 2 * np.pi, 6)
    poses = []
    for k in range(num_frames):
        s = k / max(num_frames - 1, 1)
        theta = theta0 + direction * arc * s
        wobble = 1.0 + 0.08 * np.sin(2 * np.pi * 1.3 * s + phases[0])
        position = np.array([room.free_centre[0] + a * wobble * np.cos(theta),
                             room.free_centre[1] + b * wobble * np.sin(theta),
                             height + 0.06 * np.sin(2 * np.pi * 0.9 * s + phases[1])])
        # look across the room (past the centre) with a slow sideways sweep and a downward tilt
        yaw = theta + np.pi + 0.7 * np.sin(2 * np.pi * 0.6 * s + phases[2])
        pitch = -np.deg2rad(22 + 7 * np.sin(2 * np.pi * 0.8 * s + phases[3]))
        forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
        roll = np.deg2rad(2.0) * np.sin(2 * np.pi * 1.1 * s + phases[4])
        up = np.array([0.0, 0.0, 1.0])
        side = np.cross(forward, up)
        side /= np.linalg.norm(side)
        up = np.cos(roll) * up + np.sin(roll) * side
        poses.append(look_at(torch.tensor(position), torch.tensor(position + forward), torch.tensor(up)))
    return torch.stack(poses)
