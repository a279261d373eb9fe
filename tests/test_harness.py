"""The evaluation harness and ``trajwp eval nav`` / ``dataset`` / ``viz episode`` on a small benchmark."""

import gzip
import json
import re

import pytest

from trajwp.cli.main import main
from trajwp.eval.harness import EvalConfig, evaluate, read_results
from trajwp.sim.episodes import EpisodeError


@pytest.mark.slow
def test_oracle_calibrates_the_metrics(small_dataset, tmp_path):
    out, _ = small_dataset
    metrics = evaluate(out, "val_unseen", tmp_path / "run", EvalConfig(agent="oracle", resolution=16), workers=2)
    assert metrics["episodes"] == 8
    assert metrics["sr"] == 1.0 and metrics["spl"] >= 0.95 and metrics["osr"] == 1.0
    assert metrics["ne"] < 0.5 and metrics["ndtw"] > 0.9 and metrics["cr"] < 0.05
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["metrics"]["sr"] == 1.0


@pytest.mark.slow
def test_ray_tasks_give_the_rows_of_the_process_pool_and_resume(small_dataset, tmp_path):
    pytest.importorskip("ray")
    out, _ = small_dataset
    config = EvalConfig(agent="random", resolution=8)
    pool = evaluate(out, "val_unseen", tmp_path / "pool", config, episodes=4, workers=2)
    argv = ["eval", "nav", "--data", str(out), "--split", "val_unseen", "--agent", "random", "--resolution", "8"]
    assert main([*argv, "--episodes", "2", "--ray", "--workers", "2", "--out", str(tmp_path / "ray")]) == 0
    assert len(read_results(tmp_path / "ray" / "episodes.jsonl")) == 2
    resumed = evaluate(out, "val_unseen", tmp_path / "ray", config, episodes=4, workers=2)  # the same run folder
    assert resumed == pool
    assert read_results(tmp_path / "ray" / "episodes.jsonl") == read_results(tmp_path / "pool" / "episodes.jsonl")


def test_baselines_are_worse_than_the_oracle(small_dataset, tmp_path):
    out, _ = small_dataset
    random = evaluate(out, "val_unseen", tmp_path / "random", EvalConfig(agent="random", resolution=8), episodes=4)
    forward = evaluate(out, "val_unseen", tmp_path / "forward", EvalConfig(agent="forward", resolution=8), episodes=4)
    for metrics in (random, forward):
        assert metrics["spl"] < 0.9 and metrics["episodes"] == 4


def test_a_rerun_skips_finished_episodes_and_survives_a_torn_line(small_dataset, tmp_path):
    out, _ = small_dataset
    run = tmp_path / "run"
    evaluate(out, "val_seen", run, EvalConfig(agent="oracle", resolution=8), episodes=2)
    lines = (run / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 2
    with (run / "episodes.jsonl").open("a") as handle:
        handle.write('{"episode_id": 99, "ne": ')  # a killed run's half-written line
    metrics = evaluate(out, "val_seen", run, EvalConfig(agent="oracle", resolution=8), episodes=4)
    rows = (run / "episodes.jsonl").read_text().splitlines()
    assert len(rows) == 4 and metrics["episodes"] == 4
    assert rows[:2] == lines  # the finished episodes were not run again
    row = json.loads(rows[-1])
    for key in (
        "episode_id",
        "ne",
        "osr",
        "sr",
        "spl",
        "ndtw",
        "sdtw",
        "path_length",
        "steps",
        "cr",
        "path",
        "actions",
    ):
        assert key in row
    assert row["actions"][-1] == 0 and len(row["path"]) == row["steps"] + 1
    assert set(read_results(run / "episodes.jsonl")) == {json.loads(r)["episode_id"] for r in rows}


def _corrupt_copy(src, dst, change):
    (dst / "val_unseen").mkdir(parents=True)
    with gzip.open(src / "val_unseen" / "val_unseen.json.gz", "rt") as handle:
        data = json.load(handle)
    change(data["episodes"][0])
    with gzip.open(dst / "val_unseen" / "val_unseen.json.gz", "wt") as handle:
        json.dump(data, handle)
    (dst / "scenes").symlink_to(src / "scenes")
    return data["episodes"][0]["episode_id"]


@pytest.mark.parametrize(
    ("change", "message", "names_episode"),
    [
        (lambda e: e.pop("goals"), "has no goals", False),  # a split-level error: a test split
        (lambda e: e.update(trajectory_id="seven"), "field 'trajectory_id' must be int", True),
        (lambda e: e.update(scene_id="scenes/nowhere/scene.glb"), "does not resolve", True),
        (lambda e: e["goals"][0].update(position=[50.0, 0.0, 50.0]), "goal .* is off the navigable space", True),
    ],
)
def test_bad_episodes_get_one_line_naming_episode_and_field(
    small_dataset, tmp_path, capsys, change, message, names_episode
):
    out, _ = small_dataset
    data = tmp_path / "data"
    episode_id = _corrupt_copy(out, data, change)
    code = main(
        [
            "eval",
            "nav",
            "--data",
            str(data),
            "--split",
            "val_unseen",
            "--agent",
            "oracle",
            "--episodes",
            "1",
            "--resolution",
            "8",
            "--out",
            str(tmp_path / "r"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert not names_episode or f"episode {episode_id}" in err[0], err[0]
    assert re.search(message, err[0]), err[0]


def test_unknown_agent_and_split(small_dataset, tmp_path, capsys):
    out, _ = small_dataset
    assert (
        main(
            [
                "eval",
                "nav",
                "--data",
                str(out),
                "--split",
                "val_unseen",
                "--agent",
                "genius",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    assert "unknown agent 'genius'" in capsys.readouterr().err
    assert (
        main(["eval", "nav", "--data", str(out), "--split", "test", "--agent", "oracle", "--out", str(tmp_path / "r")])
        == 2
    )
    assert "unknown split 'test'" in capsys.readouterr().err
    with pytest.raises(EpisodeError, match="unknown backend"):
        EvalConfig(backend="unity")


def test_cli_eval_json_and_viz_episode(small_dataset, tmp_path, capsys):
    out, _ = small_dataset
    run = tmp_path / "run"
    code = main(
        [
            "eval",
            "nav",
            "--data",
            str(out),
            "--split",
            "val_seen",
            "--agent",
            "oracle",
            "--episodes",
            "2",
            "--resolution",
            "8",
            "--out",
            str(run),
            "--json",
        ]
    )
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) == {"ne", "osr", "sr", "spl", "ndtw", "sdtw", "path_length", "steps", "cr", "episodes"} | {
        "moves",
        "collisions_per_move",
        "collisions_per_metre",
    }
    first = json.loads((run / "episodes.jsonl").read_text().splitlines()[0])["episode_id"]
    picture = tmp_path / "ep.png"
    assert (
        main(
            [
                "viz",
                "episode",
                "--data",
                str(out),
                "--split",
                "val_seen",
                "--episode",
                str(first),
                "--run",
                str(run),
                "--out",
                str(picture),
            ]
        )
        == 0
    )
    assert picture.stat().st_size > 10_000
    assert (
        main(["viz", "episode", "--data", str(out), "--split", "val_seen", "--episode", "9999", "--out", str(picture)])
        == 2
    )


def test_cli_dataset_generate(tmp_path, capsys):
    code = main(
        [
            "dataset",
            "generate",
            "--out",
            str(tmp_path / "d"),
            "--train-scenes",
            "1",
            "--val-unseen-scenes",
            "1",
            "--episodes-per-scene",
            "3",
            "--val-seen-per-scene",
            "1",
            "--workers",
            "1",
            "--json",
        ]
    )
    assert code == 0
    manifest = json.loads(capsys.readouterr().out)
    assert manifest["episodes"] == {"train": 3, "val_seen": 1, "val_unseen": 3}


def test_spread_takes_the_episodes_evenly_over_the_split(small_dataset):
    from trajwp.eval.harness import select_episodes
    from trajwp.sim.episodes import read_split

    episodes = read_split(small_dataset[0] / "train" / "train.json.gz").episodes
    ids = [e.episode_id for e in episodes]
    n = len(ids)
    assert [e.episode_id for e in select_episodes(episodes, 3, spread=True)] == [
        ids[0],
        ids[round((n - 1) / 2)],
        ids[-1],
    ]
    assert select_episodes(episodes, 3) == episodes[:3] and select_episodes(episodes, n + 5, spread=True) == episodes
    assert {e.scene_id for e in select_episodes(episodes, 2, spread=True)} == {e.scene_id for e in episodes}
