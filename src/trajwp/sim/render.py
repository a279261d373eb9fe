"""Panoramic RGB-D-semantic rendering by ray casting.

Camera frame as Habitat's: x right, y up, looking down -z. The pixel rays of one view are cached per
(resolution, hfov) with a forward component of exactly 1, so the Embree ray parameter of a hit *is* the
depth along the optical axis (what Habitat's depth sensor reports), not the range along the ray.
The 12 views follow :func:`trajwp.geometry.panorama_view_headings` (view 0 forward, then clockwise).

RGB is the hit triangle's colour, modulated by a world-space texture (planks, tiles, speckle, grid)
and Lambertian shading under a fixed light; semantic is the object id hit (0 where nothing was hit).
Depth is metres, clipped to [min_depth, max_depth]; a ray that hits nothing reads 0, as in Habitat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from trajwp.geometry import panorama_view_headings, yaw_rotation_matrix
from trajwp.sim.config import CameraConfig
from trajwp.sim.raycast import RayCaster
from trajwp.sim.scene import Scene
from trajwp.sim.semantics import Texture

_LIGHT = np.array([0.35, 0.85, 0.4]) / np.linalg.norm([0.35, 0.85, 0.4])


@dataclass(frozen=True)
class Panorama:
    """One panoramic observation.

    Attributes:
        rgb: (V, N, N, 3) uint8.
        depth: (V, N, N) float32, metres along the optical axis, clipped; 0 where nothing was hit.
        semantic: (V, N, N) int32 object id (0: nothing).
        headings: (V,) float64 world yaw of every view, radians.
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    headings: np.ndarray


@lru_cache(maxsize=8)
def camera_rays(resolution: int, hfov_deg: float) -> np.ndarray:
    """(N*N, 3) float32 camera-frame ray directions through pixel centres, row-major from the top-left
    pixel, with z = -1 (so ``t`` along them equals the depth along the optical axis)."""
    half = math.tan(math.radians(hfov_deg) / 2.0)
    centres = (np.arange(resolution) + 0.5) / resolution * 2.0 - 1.0
    x = np.tile(centres * half, resolution)
    y = np.repeat(-centres * half, resolution)
    rays = np.stack([x, y, -np.ones_like(x)], axis=1).astype(np.float32)
    rays.setflags(write=False)
    return rays


def _texture_factor(code: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(P,) brightness factors in [0.7, 1.0] of the procedural textures at world points (P, 3)."""
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    factor = np.ones(len(code), np.float32)
    stripes = code == Texture.STRIPES
    factor[stripes] = np.where(np.floor((x[stripes] + z[stripes]) / 0.2) % 2 == 0, 1.0, 0.82)
    checker = code == Texture.CHECKER
    cells = np.floor(x[checker] / 0.3) + np.floor(y[checker] / 0.3) + np.floor(z[checker] / 0.3)
    factor[checker] = np.where(cells % 2 == 0, 1.0, 0.78)
    speckle = code == Texture.SPECKLE
    h = np.sin(
        np.floor(x[speckle] * 40) * 12.9898 + np.floor(y[speckle] * 40) * 78.233 + np.floor(z[speckle] * 40) * 37.719
    )
    factor[speckle] = 0.8 + 0.2 * (np.abs(h * 43758.5453) % 1.0)
    grid = code == Texture.GRID
    near_line = (np.abs((x[grid] + z[grid]) / 0.25 % 1.0 - 0.5) > 0.45) | (np.abs(y[grid] / 0.25 % 1.0 - 0.5) > 0.45)
    factor[grid] = np.where(near_line, 0.7, 1.0)
    return factor


class PanoramaRenderer:
    """Renders :class:`Panorama` observations of a scene.

    Args:
        scene: the scene.
        camera: the sensor rig.
        raycaster: an existing :class:`RayCaster` of the scene, to share Embree's build.
    """

    def __init__(self, scene: Scene, camera: CameraConfig | None = None, raycaster: RayCaster | None = None) -> None:
        self.scene = scene
        self.camera = camera or CameraConfig()
        self.raycaster = raycaster or RayCaster(scene, threads=self.camera.threads)
        shade = 0.55 + 0.45 * np.abs(scene.face_normals @ _LIGHT)
        self._face_rgb = scene.face_colors.astype(np.float32) * shade[:, None].astype(np.float32)
        self._face_texture = scene.face_texture
        rays = camera_rays(self.camera.resolution, self.camera.hfov_deg)
        rotations = [yaw_rotation_matrix(h) for h in panorama_view_headings(0.0, self.camera.num_views)]
        self._panorama_rays = np.concatenate([rays @ r.T.astype(np.float32) for r in rotations])

    def view_rays(self, heading: float) -> np.ndarray:
        """(V * N * N, 3) float32 world ray directions of every view for an agent at ``heading``,
        view-major then row-major pixels."""
        # Elementwise rather than a matmul: BLAS threads would fight the ray caster's for the cores.
        c, s = np.float32(math.cos(heading)), np.float32(math.sin(heading))
        base = self._panorama_rays
        rays = np.empty_like(base)
        rays[:, 0] = c * base[:, 0] + s * base[:, 2]
        rays[:, 1] = base[:, 1]
        rays[:, 2] = c * base[:, 2] - s * base[:, 0]
        return rays

    def render(self, position: np.ndarray | list[float], heading: float) -> Panorama:
        """The panorama of an agent standing at ``position`` [x, y, z] (y on the floor) facing ``heading``
        (Habitat yaw, radians)."""
        cam = self.camera
        n, views = cam.resolution, cam.num_views
        eye = np.asarray(position, dtype=np.float32) + np.array([0.0, cam.height, 0.0], np.float32)
        directions = self.view_rays(heading)
        origins = np.broadcast_to(eye, directions.shape)
        t, tri = self.raycaster.cast(origins, directions)
        # Work on every ray (nearly all hit indoors) and blank the misses, instead of boolean gathers.
        hit = tri >= 0
        safe_tri = np.where(hit, tri, 0)
        safe_t = np.where(hit, t, 0.0).astype(np.float32)
        depth = np.where(hit, np.clip(safe_t, cam.min_depth, cam.max_depth), 0.0).astype(np.float32)
        semantic = np.where(hit, self.scene.face_object[safe_tri], 0).astype(np.int32)
        points = directions * safe_t[:, None]
        points += eye
        factor = _texture_factor(self._face_texture[safe_tri], points) * hit
        rgb = (self._face_rgb[safe_tri] * factor[:, None]).astype(np.uint8)
        return Panorama(
            rgb=rgb.reshape(views, n, n, 3),
            depth=depth.reshape(views, n, n),
            semantic=semantic.reshape(views, n, n),
            headings=panorama_view_headings(heading, views),
        )
