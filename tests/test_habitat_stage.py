"""What trajwp hands habitat-sim, checked without it: the y-up stage config and the collision rule."""

import json

import numpy as np

from trajwp.sim.habitat_stage import ensure_y_up_stage, habitat_collided
from trajwp.sim.scene_io import scene_up_axis


def test_the_collision_rule_is_habitat_sims():
    start, requested = np.zeros(3), np.array([0.25, 0.0, 0.0])
    assert not habitat_collided(start, requested, requested)  # the full step
    assert habitat_collided(start, requested, start)  # blocked
    assert habitat_collided(start, requested, np.array([0.2, 0.0, 0.05]))  # slid: shorter
    assert not habitat_collided(start, requested, np.array([0.25, 0.1, 0.0]))  # up a step: longer, no collision


def test_a_trajwp_scene_gets_a_y_up_stage_and_a_scan_stays_z_up(tmp_path, apartments):
    from trajwp.sim.scene_io import save_scene

    folder = save_scene(apartments[0], tmp_path / "scene")
    glb = folder / "scene.glb"
    assert scene_up_axis(glb) == "y"
    config = json.loads((folder / "scene.stage_config.json").read_text())
    assert config["up"] == [0, 1, 0] and config["front"] == [0, 0, -1] and config["render_asset"] == "scene.glb"
    before = (folder / "scene.stage_config.json").stat().st_mtime_ns
    assert ensure_y_up_stage(glb) == folder / "scene.stage_config.json"
    assert (folder / "scene.stage_config.json").stat().st_mtime_ns == before  # already right: not rewritten
    scan = tmp_path / "17DRP5sb8fy.glb"
    scan.write_bytes(glb.read_bytes())
    assert scene_up_axis(scan) == "z"  # no trajwp sidecar: an MP3D scan, habitat-sim's own frame
    assert json.loads(ensure_y_up_stage(scan).read_text())["render_asset"] == "17DRP5sb8fy.glb"
