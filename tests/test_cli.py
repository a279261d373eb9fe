"""The command line: every subcommand end to end, and one-line errors for a user's mistakes."""

import json

import numpy as np
import pytest

from trajwp.cli.main import main


def run(capsys, *argv):
    try:
        code = main(list(argv))
    except SystemExit as exit_info:  # argparse's refusals
        code = exit_info.code
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.fixture(scope="module")
def scene_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("scene")
    assert main(["scene", "generate", "--seed", "1", "--out", str(out)]) == 0
    return out


def test_every_command_has_help(capsys):
    for argv in (
        ["--help"],
        ["demo", "--help"],
        ["scene", "--help"],
        *[["scene", c, "--help"] for c in ("generate", "render", "geodesic", "walk", "topdown")],
        ["collect", "--help"],
        ["viz", "tsdf", "--help"],
    ):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 0
        assert "usage:" in capsys.readouterr().out


def test_render_help_states_the_heading_convention(capsys):
    with pytest.raises(SystemExit):
        main(["scene", "render", "--help"])
    out = capsys.readouterr().out
    assert "0 faces -z" in out and "counter-clockwise" in out


def test_generate_writes_the_scene_and_json_summary(tmp_path, capsys):
    code, out, _ = run(capsys, "scene", "generate", "--seed", "2", "--out", str(tmp_path / "s"), "--json")
    assert code == 0
    summary = json.loads(out)
    assert (tmp_path / "s" / "scene.glb").is_file() and (tmp_path / "s" / "scene.json").is_file()
    assert 5 <= len(summary["rooms"]) <= 10 and summary["seed"] == 2 and summary["style"] == "cluttered"


def _navigable_point(scene_dir):
    from trajwp.sim.pathfinder import PathFinder
    from trajwp.sim.scene_io import load_scene

    pf = PathFinder(load_scene(scene_dir))
    return pf, pf.random_navigable_point(np.random.default_rng(0))


def test_render_writes_the_panorama_arrays(scene_dir, tmp_path, capsys):
    _, p = _navigable_point(scene_dir)
    out = tmp_path / "pano.npz"
    code, _, err = run(
        capsys,
        "scene",
        "render",
        str(scene_dir),
        "--position",
        *map(str, p),
        "--heading",
        "30",
        "--resolution",
        "24",
        "--out",
        str(out),
    )
    assert code == 0, err
    arrays = np.load(out)
    assert arrays["rgb"].shape == (12, 24, 24, 3) and arrays["rgb"].dtype == np.uint8
    assert arrays["depth"].shape == (12, 24, 24) and arrays["depth"].dtype == np.float32
    assert arrays["semantic"].shape == (12, 24, 24) and np.issubdtype(arrays["semantic"].dtype, np.integer)
    assert 0.0 < arrays["depth"].max() <= 10.0
    # Categories agree with the objects the semantic ids name.
    from trajwp.sim.scene_io import load_scene

    scene = load_scene(scene_dir)
    names = arrays["category_names"]
    ids = arrays["semantic"][arrays["semantic"] > 0]
    expected = [scene.objects[int(i)].category for i in ids[:50]]
    assert [names[c] for c in arrays["category"][arrays["semantic"] > 0][:50]] == expected


def test_geodesic_json_matches_the_library(scene_dir, capsys):
    pf, a = _navigable_point(scene_dir)
    b = pf.random_navigable_point(np.random.default_rng(5))
    code, out, _ = run(
        capsys, "scene", "geodesic", str(scene_dir), "--from", *map(str, a), "--to", *map(str, b), "--json"
    )
    assert code == 0
    result = json.loads(out)
    assert result["geodesic_distance"] == pytest.approx(pf.geodesic_distance(a, b), rel=1e-6)
    path = np.array(result["path"])
    np.testing.assert_allclose(path[0], a, atol=1e-9)
    np.testing.assert_allclose(path[-1], b, atol=1e-9)


def test_walk_reports_the_final_pose(scene_dir, capsys):
    _, p = _navigable_point(scene_dir)
    code, out, _ = run(
        capsys,
        "scene",
        "walk",
        str(scene_dir),
        "--position",
        *map(str, p),
        "--heading",
        "0",
        "--actions",
        "TURN_LEFT",
        "2",
        "3",
        "STOP",
        "--json",
    )
    assert code == 0
    result = json.loads(out)
    assert result["steps_taken"] == 4 and result["called_stop"]
    assert result["heading_deg"] == pytest.approx(15.0)


def test_topdown_and_the_oracle_demo_write_pictures(scene_dir, tmp_path, capsys):
    code, _, _ = run(capsys, "scene", "topdown", str(scene_dir), "--out", str(tmp_path / "map.png"))
    assert code == 0 and (tmp_path / "map.png").stat().st_size > 10_000
    argv = ["demo", "--oracle", "--seed", "3", "--out", str(tmp_path / "demo"), "--resolution", "32", "--json"]
    code, out, _ = run(capsys, *argv)
    assert code == 0
    result = json.loads(out)
    assert result["final_distance_to_goal"] < 0.25 and result["spl"] > 0.9
    for name in ("panorama.png", "topdown.png", "scene/scene.glb"):
        assert (tmp_path / "demo" / name).is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["scene", "render", "{scene}", "--position", "99", "0", "99", "--out", "{tmp}/x.npz"],
            "off the navigable space",
        ),
        (
            ["scene", "render", "{scene}", "--position", "0", "0", "0", "--resolution", "0", "--out", "{tmp}/x.npz"],
            "resolution",
        ),
        (["scene", "walk", "{scene}", "--position", "{p}", "--actions", "JUMP"], "unknown action"),
        (["scene", "topdown", "{tmp}/missing.glb", "--out", "{tmp}/x.png"], "not found"),
        (["scene", "topdown", "{tmp}/corrupt.glb", "--out", "{tmp}/x.png"], "corrupt.glb"),
        (["scene", "geodesic", "{tmp}/wall.obj", "--from", "0", "0", "0", "--to", "1", "0", "1"], "no floor"),
    ],
)
def test_user_mistakes_get_one_line_and_exit_2(scene_dir, tmp_path, capsys, argv, message):
    import trimesh

    (tmp_path / "corrupt.glb").write_bytes(b"not a mesh at all")
    trimesh.creation.box((0.1, 3.0, 4.0)).export(tmp_path / "wall.obj")
    _, p = _navigable_point(scene_dir)
    expanded = []
    for a in argv:
        if a == "{p}":
            expanded += [str(v) for v in p]
        else:
            expanded.append(a.format(scene=scene_dir, tmp=tmp_path))
    code, _, err = run(capsys, *expanded)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("trajwp: error:") and message in lines[0], err
    assert "Traceback" not in err


def test_snap_moves_an_off_navmesh_position(scene_dir, tmp_path, capsys):
    code, out, _ = run(
        capsys,
        "scene",
        "render",
        str(scene_dir),
        "--position",
        "0",
        "0",
        "99",
        "--snap",
        "--resolution",
        "8",
        "--out",
        str(tmp_path / "x.npz"),
        "--json",
    )
    assert code == 0
    assert json.loads(out)["position"][2] < 99
