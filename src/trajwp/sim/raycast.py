"""Ray casting against a scene with Embree (embreex, called directly).

One Embree scene per :class:`~trajwp.sim.scene.Scene`; rays are split over threads (embreex releases
the GIL while Embree traces), which on 2 cores nearly halves a panorama's time.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from trajwp.sim.scene import Scene


class RayCaster:
    """First hits of batches of rays.

    Args:
        scene: the scene to trace.
        threads: how many threads split each batch.
    """

    def __init__(self, scene: Scene, threads: int = 2) -> None:
        from embreex import mesh_construction, rtcore_scene

        self._scene = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self._scene, scene.vertices, scene.faces)
        self.threads = max(1, threads)
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trace rays.

        Args:
            origins: (R, 3) float32 ray origins, metres.
            directions: (R, 3) float32 directions, not necessarily unit: the hit point is
                ``origin + t * direction``.

        Returns:
            t: (R,) float32 ray parameter of the first hit (inf where nothing was hit).
            triangle: (R,) int32 index of the triangle hit, -1 where nothing was hit.
        """
        origins = np.ascontiguousarray(origins, dtype=np.float32)
        directions = np.ascontiguousarray(directions, dtype=np.float32)
        n = len(origins)
        if self._pool is None or n < 4096:
            hits = [self._scene.run(origins, directions, output=1)]
        else:
            bounds = np.linspace(0, n, self.threads + 1).astype(int)
            hits = list(
                self._pool.map(
                    lambda k: self._scene.run(
                        origins[bounds[k] : bounds[k + 1]], directions[bounds[k] : bounds[k + 1]], output=1
                    ),
                    range(self.threads),
                )
            )
        triangle = np.concatenate([h["primID"] for h in hits]).astype(np.int32)
        t = np.concatenate([h["tfar"] for h in hits]).astype(np.float32)
        t[triangle < 0] = np.inf
        return t, triangle
