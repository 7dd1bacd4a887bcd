"""Cascaded shadow maps on the CPU: one light matrix per cascade, and the SSAO kernel and noise.

Cascades (REFERENCE.md section 7): planes [1, 2000, 4000, 10000, 100000]; per cascade the
camera frustum slice's 8 corners (camera-relative, as every GPU position is) are fitted by an
orthographic light box looking along the light direction; its depth range is stretched x10
(the learnopengl recipe the original follows) so occluders in front of the slice still cast.
"""

from __future__ import annotations

import numpy as np

from shaderkit.renderer.scene.camera import Camera, perspective

CASCADE_PLANES = (1.0, 2000.0, 4000.0, 10000.0, 100000.0)
Z_STRETCH = 10.0


def _look_along(direction: np.ndarray) -> np.ndarray:
    """Rotation looking along ``direction`` (camera at the origin, -z forward)."""
    forward = direction / np.linalg.norm(direction)
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    m = np.eye(4)
    m[:3, :3] = np.stack([right, np.cross(right, forward), -forward])
    return m


def _ortho(left, right, bottom, top, near, far) -> np.ndarray:
    m = np.eye(4)
    m[0, 0] = 2.0 / (right - left)
    m[1, 1] = 2.0 / (top - bottom)
    m[2, 2] = -2.0 / (far - near)
    m[0, 3] = -(right + left) / (right - left)
    m[1, 3] = -(top + bottom) / (top - bottom)
    m[2, 3] = -(far + near) / (far - near)
    return m


def slice_corners(camera: Camera, near: float, far: float) -> np.ndarray:
    """(8, 3) camera-relative corners of the frustum between ``near`` and ``far``."""
    inv = np.linalg.inv(perspective(camera.fov_deg, camera.aspect, near, far) @ camera.view_rotation())
    ndc = np.array([[x, y, z, 1.0] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64)
    world = ndc @ inv.T
    return world[:, :3] / world[:, 3:4]


def cascade_matrix(camera: Camera, light_dir, near: float, far: float) -> np.ndarray:
    corners = slice_corners(camera, near, far)
    view = _look_along(np.asarray(light_dir[:3], dtype=np.float64))
    view[:3, 3] = -view[:3, :3] @ corners.mean(axis=0)
    local = corners @ view[:3, :3].T + view[:3, 3]
    lo, hi = local.min(axis=0), local.max(axis=0)
    min_z = lo[2] * Z_STRETCH if lo[2] < 0 else lo[2] / Z_STRETCH
    max_z = hi[2] / Z_STRETCH if hi[2] < 0 else hi[2] * Z_STRETCH
    return _ortho(lo[0], hi[0], lo[1], hi[1], -max_z, -min_z) @ view


def shadow_config(camera: Camera, light_dir, cascades: int, map_size: int,
                  planes=CASCADE_PLANES) -> dict:
    """Values for the ``shadow_config`` block (unused cascades keep identity matrices)."""
    matrices = [np.eye(4) for _ in range(4)]
    for i in range(cascades):
        matrices[i] = cascade_matrix(camera, light_dir, planes[i], planes[i + 1])
    return {"light_space_view_proj_matrix": np.stack(matrices), "cascade_planes": tuple(planes),
            "shadowmap_size": (float(map_size), float(map_size))}


def ssao_kernel(size: int, seed: int = 1) -> np.ndarray:
    """(size, 3) hemisphere samples (z >= 0) scaled by lerp(0.1, 1, (i / size)^2), seeded."""
    rng = np.random.default_rng(seed)
    samples = np.empty((size, 3))
    for i in range(size):
        v = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(0, 1)])
        v = v / max(np.linalg.norm(v), 1e-9) * rng.uniform(0, 1)
        t = (i / size) ** 2
        samples[i] = v * (0.1 + 0.9 * t)
    return samples.astype(np.float32)


def ssao_noise(seed: int = 2) -> np.ndarray:
    """(4, 4, 3) random rotations around z (tiled over the screen)."""
    angle = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, (4, 4))
    # unit length by construction: the shader normalises, so no sample may be near zero
    return np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], -1).astype(np.float32)
