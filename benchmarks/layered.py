"""Speed of the layered navigable space on a scan-sized mesh (median of repeated runs).

    python benchmarks/layered.py [--triangles 600000] [--repeats 3] [--json]

The mesh: a procedural two-storey home stretched to 30 x 30 m and subdivided until it has at least
``--triangles`` triangles (MP3D's habitat meshes have 0.5-1 M), written as a .glb. Figures: loading
it and building its layered space without a cache (issue target <= 30 s on 2 cores), loading it again
from the cache beside it (<= 2 s), and a one-to-all geodesic over both storeys (<= 100 ms), beside
the single-storey PathFinder's one-to-all geodesic on the ground storey for scale.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np
import trimesh

from timing import median_seconds
from trajwp.sim.config import AgentConfig
from trajwp.sim.navigable_space import build_pathfinder, cache_path
from trajwp.sim.pathfinder import PathFinder
from trajwp.sim.scene_io import load_mesh
from trajwp.world.two_storey import generate_two_storey


def scan_like_mesh(seed: int, triangles: int, side: float = 30.0) -> trimesh.Trimesh:
    scene = generate_two_storey(seed, kind="straight")
    vertices = scene.vertices.astype(np.float64)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    vertices[:, [0, 2]] = (vertices[:, [0, 2]] - lo[[0, 2]]) * (side / (hi[[0, 2]] - lo[[0, 2]]))
    mesh = trimesh.Trimesh(vertices, scene.faces, process=False)
    while len(mesh.faces) < triangles:
        mesh = mesh.subdivide()
    return mesh


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--triangles", type=int, default=600_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    agent = AgentConfig()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "scan.glb"
        mesh = scan_like_mesh(args.seed, args.triangles)
        mesh.export(path)
        scene = load_mesh(path)

        def build_fresh() -> None:
            for stale in path.parent.glob("*.npz"):
                stale.unlink()
            build_pathfinder(load_mesh(path), agent)

        build = median_seconds(build_fresh, args.repeats, warmup=0)
        cached = median_seconds(lambda: build_pathfinder(load_mesh(path), agent), args.repeats)
        load = median_seconds(lambda: load_mesh(path), args.repeats)
        pf = build_pathfinder(scene, agent)
        rng = np.random.default_rng(args.seed)
        goals = [pf.random_navigable_point(rng) for _ in range(args.repeats + 1)]
        pf.distance_field(goals[-1])  # compiles the kernel

        def one_to_all() -> None:
            pf._fields.clear()
            pf.distance_field(goals[0])

        geodesic = median_seconds(one_to_all, args.repeats)
        flat = PathFinder(scene, agent)
        ground = flat.random_navigable_point(rng)
        flat_geodesic = median_seconds(lambda: (flat._fields.clear(), flat.distance_field(ground)), args.repeats)
        results = {
            "triangles": len(mesh.faces),
            "extent_m": [round(float(v), 1) for v in scene.bounds[1] - scene.bounds[0]],
            "nodes": int(pf.layers.size),
            "navigable_nodes": int(pf.layers.navigable.sum()),
            "load_mesh_s": load,
            "load_and_build_s": build,
            "load_from_cache_s": cached,
            "cache_mb": cache_path(scene, path, agent, pf.grid).stat().st_size / 1e6,
            "one_to_all_geodesic_ms": geodesic * 1e3,
            "single_storey_geodesic_ms": flat_geodesic * 1e3,
        }
    if args.json:
        print(json.dumps(results, indent=1))
        return
    print(f"mesh: {results['triangles']:,} triangles, {results['extent_m']} m, {results['nodes']:,} surface cells")
    print(f"load the mesh:                 {load:6.2f} s")
    print(f"load + build the layered space: {build:6.2f} s   (target <= 30 s)")
    print(f"load + read the cache:          {cached:6.2f} s   (target <= 2 s; {results['cache_mb']:.1f} MB)")
    print(f"one-to-all geodesic, 2 storeys: {geodesic * 1e3:6.1f} ms  (target <= 100 ms)")
    print(f"one-to-all geodesic, ground storey only (PathFinder, scikit-fmm): {flat_geodesic * 1e3:.1f} ms")


if __name__ == "__main__":
    main()
