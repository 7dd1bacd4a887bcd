"""The camera: float64 on the CPU, camera-relative for the GPU (REFERENCE.md sections 3 and 9).

Positions handed to the GPU are ``world - camera.position`` computed in float64 and only then
cast to float32, so a vertex 5 km away keeps sub-millimetre precision even at Mercator
y = 5.9e6 m (where float32 itself only resolves 0.5 m).  ``view`` is therefore the rotation
alone (the camera sits at the origin), as in the original's camera UBO.  Matrices are in maths
convention (``M @ v``; ``M[row][col]``), the form ``shaderkit.ubo`` packs column-major.
Conventions are OpenGL's: the camera looks down -z, y is up, clip depth -1..1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from shaderkit.renderer.errors import UsageError
from shaderkit.renderer.terrain.geo import lat_lon_alt_to_world, world_to_lat_lon_alt

MAX_VIEWPORT = 16384  # the largest texture size GL implementations commonly allow
DEFAULT_VIEWPORT = (1920, 1080)
_WORLD_UP = np.array([0.0, 0.0, 1.0])
_NORTH = np.array([0.0, 1.0, 0.0])  # up vector when looking straight down or up (as the original)


def check_viewport(viewport) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in viewport)
        exact = all(float(v) == int(v) for v in viewport)
    except (TypeError, ValueError):
        raise UsageError(f"viewport must be (width, height), got {viewport!r}") from None
    if not exact or not (1 <= w <= MAX_VIEWPORT and 1 <= h <= MAX_VIEWPORT):
        raise UsageError(f"viewport {tuple(viewport)} out of range: width and height must be "
                         f"integers 1..{MAX_VIEWPORT}")
    return w, h


def perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """glm::perspective (right-handed, clip z -1..1), float64."""
    f = 1.0 / math.tan(math.radians(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def _vector3(value, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise UsageError(f"{what} must be three finite numbers, got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class Camera:
    """A perspective camera at ``position`` looking at ``target`` (world metres, float64)."""

    position: np.ndarray
    target: np.ndarray
    viewport: tuple[int, int] = DEFAULT_VIEWPORT
    fov_deg: float = 60.0
    near: float = 1.0
    far: float = 1e6
    axes: np.ndarray = field(init=False, repr=False)  # rows: right, up, back (camera x, y, z)

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "position", _vector3(self.position, "camera position"))
        set_(self, "target", _vector3(self.target, "look-at point"))
        set_(self, "viewport", check_viewport(self.viewport))
        if not 0.0 < float(self.fov_deg) < 180.0:
            raise UsageError(f"fov must be between 0 and 180 degrees, got {self.fov_deg}")
        if not 0.0 < float(self.near) < float(self.far) < math.inf:
            raise UsageError(f"need 0 < near < far < inf, got near {self.near}, far {self.far}")
        forward = self.target - self.position
        length = np.linalg.norm(forward)
        if not length > 0.0:
            raise UsageError("camera position and look-at point coincide")
        forward = forward / length
        up = _WORLD_UP if abs(forward @ _WORLD_UP) < 1.0 - 1e-12 else _NORTH
        right = np.cross(forward, up)
        right /= np.linalg.norm(right)
        set_(self, "axes", np.stack([right, np.cross(right, forward), -forward]))

    # ---- construction ----------------------------------------------------------------
    @classmethod
    def from_lat_lon_alt(cls, eye, target, **kwargs) -> "Camera":
        """Free camera: ``eye`` and ``target`` are (lat, lon, alt metres)."""
        return cls(lat_lon_alt_to_world(*_vector3(eye, "eye")), lat_lon_alt_to_world(*_vector3(target, "target")),
                   **kwargs)

    def with_viewport(self, viewport) -> "Camera":
        return Camera(self.position, self.target, viewport, self.fov_deg, self.near, self.far)

    # ---- axes and derived points -------------------------------------------------------
    @property
    def forward(self) -> np.ndarray:
        return -self.axes[2]

    @property
    def aspect(self) -> float:
        return self.viewport[0] / self.viewport[1]

    def lat_lon_alt(self) -> np.ndarray:
        return world_to_lat_lon_alt(self.position)

    def look_at_point(self, distance: float = 1000.0) -> np.ndarray:
        """The point ``distance`` world units along the view direction (the URL's ``lookat``)."""
        return self.position + self.forward * distance

    # ---- matrices ---------------------------------------------------------------------
    def view_rotation(self) -> np.ndarray:
        """World-to-camera rotation with the camera at the origin (use on camera-relative positions)."""
        m = np.eye(4)
        m[:3, :3] = self.axes
        return m

    def view_matrix(self) -> np.ndarray:
        """Full world-to-camera matrix (float64 only: its translation needs the precision)."""
        m = self.view_rotation()
        m[:3, 3] = -self.axes @ self.position
        return m

    def projection(self) -> np.ndarray:
        return perspective(self.fov_deg, self.aspect, self.near, self.far)

    def view_projection(self) -> np.ndarray:
        """Camera-relative positions -> clip space."""
        return self.projection() @ self.view_rotation()

    def camera_config(self) -> dict[str, np.ndarray]:
        """Values for the ``camera_config`` block (scene.ubo_blocks.CAMERA_CONFIG.pack)."""
        view, proj = self.view_rotation(), self.projection()
        view_proj = proj @ view
        return {
            "position": np.append(self.position, 1.0),
            "view": view, "proj": proj, "view_proj": view_proj,
            "inv_view_proj": np.linalg.inv(view_proj), "inv_view": view.T.copy(),
            "inv_proj": np.linalg.inv(proj),
            "viewport_size": np.array(self.viewport, dtype=np.float64),
        }

    # ---- camera-relative positions ------------------------------------------------------
    def relative64(self, world) -> np.ndarray:
        return np.asarray(world, dtype=np.float64) - self.position

    def relative(self, world) -> np.ndarray:
        """World positions (..., 3) -> camera-relative float32 (subtracted in float64 first)."""
        return self.relative64(world).astype(np.float32)

    # ---- screen space -----------------------------------------------------------------
    def to_screen_space(self, world_size, distance):
        """Pixels covered by ``world_size`` at ``distance`` (the original's formula)."""
        scale = 0.5 * self.viewport[1] / math.tan(math.radians(self.fov_deg) / 2.0)
        return scale * np.asarray(world_size, dtype=np.float64) / np.asarray(distance, dtype=np.float64)

    def frustum_planes(self) -> np.ndarray:
        """(6, 4) planes (a, b, c, d), unit normals pointing inwards, in camera-relative space:
        a point p is inside when a*x + b*y + c*z + d >= 0 for all six.  Order: left, right,
        bottom, top, near, far."""
        m = self.view_projection()
        planes = np.stack([m[3] + m[0], m[3] - m[0], m[3] + m[1], m[3] - m[1], m[3] + m[2], m[3] - m[2]])
        return planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)

    def pixel_to_ndc(self, x, y) -> np.ndarray:
        """Pixel (x right, y down from the top-left, centres at +0.5) -> NDC (..., 2)."""
        w, h = self.viewport
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        return np.stack(np.broadcast_arrays(x / w * 2.0 - 1.0, 1.0 - y / h * 2.0), axis=-1)

    def ray_direction(self, ndc) -> np.ndarray:
        """Unit world direction (..., 3) of the ray through NDC (..., 2)."""
        ndc = np.asarray(ndc, dtype=np.float64)
        clip = np.concatenate([ndc, np.ones(ndc.shape[:-1] + (2,))], axis=-1)  # far plane, w = 1
        unprojected = clip @ np.linalg.inv(self.view_projection()).T
        direction = unprojected[..., :3] / unprojected[..., 3:4]
        return direction / np.linalg.norm(direction, axis=-1, keepdims=True)
