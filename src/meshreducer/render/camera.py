"""An orbit camera: pure numpy, no GL. Matrices follow the column-vector convention (clip = P · V · M · p).

The camera orbits in a Y-up "display" space. A Z-up model (Source and GoldSrc SMDs) is turned into it by
`up_basis`: model Z becomes display Y, and model +Y (where the corpus's SMD characters look) faces a
camera at yaw 0, as a Y-up model's +Z does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# Model space -> display space (Y up, camera at yaw 0 on +Z looking towards -Z).
_UP_BASIS = {
    "y": np.eye(4),
    # (x, y, z) -> (-x, z, y): a half turn about (0, 1, 1), so a proper rotation (no mirror).
    "z": np.array([[-1.0, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0], [0, 0, 0, 1]]),
}


def up_basis(up_axis: str) -> np.ndarray:
    """(4, 4) rotation from a model whose up axis is `up_axis` ("y" or "z") to the Y-up display space."""
    try:
        return _UP_BASIS[up_axis.lower()].copy()
    except KeyError:
        raise ValueError(f"up axis must be 'y' or 'z', not {up_axis!r}") from None


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    forward = target - eye
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    true_up = np.cross(right, forward)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = right, true_up, -forward
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass
class Camera:
    """Orbits `target` (model coordinates) at `distance`; yaw about the up axis, pitch above the horizon."""

    target: np.ndarray = field(default_factory=lambda: np.zeros(3))
    distance: float = 3.0
    yaw: float = 30.0  # degrees
    pitch: float = 20.0  # degrees, clamped to (-89, 89)
    fov: float = 45.0  # vertical field of view, degrees
    up_axis: str = "y"
    radius: float = 1.0  # size of the framed box (half its diagonal): sets the clip planes

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, dtype=np.float64).reshape(3).copy()
        self.pitch = _clamp_pitch(self.pitch)
        up_basis(self.up_axis)  # validates

    @classmethod
    def frame(
        cls, lo, hi, up_axis: str = "y", yaw: float = 30.0, pitch: float = 20.0, fov: float = 45.0
    ) -> Camera:
        """A camera looking at the box (lo, hi) from (yaw, pitch) with the whole box in view.

        The distance makes the box's bounding sphere fit the vertical field of view (and so any view
        at least as wide as it is high), whatever the direction.
        """
        lo = np.asarray(lo, dtype=np.float64).reshape(3)
        hi = np.asarray(hi, dtype=np.float64).reshape(3)
        radius = float(np.linalg.norm(hi - lo)) / 2.0
        if not math.isfinite(radius) or radius <= 0.0:
            radius = 1.0
        distance = radius / math.sin(math.radians(fov) / 2.0) * 1.05
        return cls((lo + hi) / 2.0, distance, yaw, pitch, fov, up_axis, radius)

    def orbit(self, dyaw: float, dpitch: float) -> None:
        self.yaw = (self.yaw + dyaw) % 360.0
        self.pitch = _clamp_pitch(self.pitch + dpitch)

    def pan(self, dx: float, dy: float) -> None:
        """Move the target sideways by `dx` and up by `dy`, in fractions of the view height at the target."""
        height = 2.0 * self.distance * math.tan(math.radians(self.fov) / 2.0)
        view = self.view_matrix().astype(np.float64)
        right, up = view[0, :3], view[1, :3]  # rows of the rotation = camera axes in model space
        self.target = self.target - (right * dx + up * dy) * height

    def zoom(self, factor: float) -> None:
        if factor > 0.0 and math.isfinite(factor):
            self.distance *= factor

    def _direction(self) -> np.ndarray:
        """Unit vector from the target to the eye, in display space."""
        yaw, pitch = math.radians(self.yaw), math.radians(self.pitch)
        return np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])

    def eye(self) -> np.ndarray:
        """The eye position in model coordinates."""
        basis = up_basis(self.up_axis)[:3, :3]
        return self.target + basis.T @ (self._direction() * self.distance)

    def view_matrix(self) -> np.ndarray:
        basis = up_basis(self.up_axis)
        target = basis[:3, :3] @ self.target
        eye = target + self._direction() * self.distance
        return (look_at(eye, target, np.array([0.0, 1.0, 0.0])) @ basis).astype(np.float32)

    def projection_matrix(self, aspect: float) -> np.ndarray:
        # Near and far bracket the framed sphere wherever the zoom puts the eye.
        near = max(self.distance - 2.0 * self.radius, self.distance * 1e-3, 1e-6)
        far = self.distance + 2.0 * self.radius
        return perspective(self.fov, max(aspect, 1e-6), near, far).astype(np.float32)

    def view_projection(self, aspect: float) -> np.ndarray:
        return (self.projection_matrix(aspect).astype(np.float64) @ self.view_matrix()).astype(np.float32)


def _clamp_pitch(pitch: float) -> float:
    return float(min(max(pitch, -89.0), 89.0))
