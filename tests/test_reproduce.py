"""``trajwp reproduce`` at the tiny preset: every stage's outputs recorded with their checksums, a
rerun skips them, ``--from`` and a changed output rerun exactly what they must, and a run killed with
``kill -9`` in the middle of a stage ends, once restarted, with the tables of an uninterrupted run."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest

from trajwp.cli.main import main
from trajwp.errors import TrajwpError
from trajwp.pipeline import PRESET_NAMES, STAGE_NAMES
from trajwp.pipeline.presets import PRESETS
from trajwp.pipeline.reproduce import STAGES, dependents, output_checksums, reproduce
from trajwp.report.reproduction_record import RECORD_FILE
from trajwp.run_folder import file_digest

pytestmark = pytest.mark.slow

TABLES = (
    "tables/predictor/table1.md",
    "tables/predictor/table2.md",
    "tables/predictor/sampling.md",
    "tables/predictor/guidance_steps.md",
    "tables/nav/table3.md",
    "tables/nav/table4.md",
)


def test_the_presets_and_stages_are_the_parsers_names():
    assert tuple(PRESETS) == PRESET_NAMES
    assert tuple(stage.name for stage in STAGES) == STAGE_NAMES
    small = PRESETS["small"]
    assert small.dataset.train_scenes == 60 and small.twp_train.epochs == 6  # the default benchmark and recipe
    seeded = small.with_seed(7)
    assert {seeded.dataset.seed, seeded.collect.seed, seeded.twp_train.seed, seeded.ten_train.seed} == {7}


def test_every_stage_ran_and_recorded_its_outputs(tiny_reproduction):
    out, record, reached = tiny_reproduction
    assert reached == [(name, False) for name in STAGE_NAMES]
    assert record["preset"] == "tiny" and record["seed"] == 0 and list(record["stages"]) == list(STAGE_NAMES)
    on_disk = json.loads((out / RECORD_FILE).read_text())
    for stage in STAGES:
        entry = on_disk["stages"][stage.name]
        assert entry["seconds"] >= 0 and entry["seed"] == 0
        assert entry["outputs"] == output_checksums(out, stage)  # every output there, with its sha256
        assert None not in entry["outputs"].values()
    assert on_disk["stages"]["twp"]["settings"]["train"]["epochs"] == 1
    table3 = (out / "tables/nav/table3.md").read_text()
    assert "| twp |" in table3 and "paper: TWP + TEN (R2R-CE)" in table3
    benchmark = json.loads((out / "tables/nav/nav_benchmark.json").read_text())
    for name, run in benchmark["runs"].items():  # Figure 5's runs on the preset's sweep_episodes, the tables' on 2
        assert run["episodes"] == (1 if run["guidance_end"] else 2), name
        done = json.loads((out / "tables/nav/runs" / name / "summary.json").read_text())
        assert done["metrics"]["episodes"] == run["episodes"] and run["intervals_95"] == done["intervals_95"]
    low, high = benchmark["runs"]["twp_val_unseen"]["intervals_95"]["sr"]
    full = next(line for line in (out / "tables/nav/table4.md").read_text().splitlines() if "(`twp`)" in line)
    assert f"[{100 * low:.1f}, {100 * high:.1f}]" in full  # SR's 95 % interval beside SR
    assert "| CWP depth-only (ETPNav) |" in (out / "tables/predictor/table1.md").read_text()
    assert (out / "report.html").stat().st_size > 50_000


def test_a_rerun_skips_what_is_done_and_from_reruns_from_a_stage(tiny_reproduction):
    out, _, _ = tiny_reproduction
    reached: list[tuple[str, bool]] = []
    reproduce(out, PRESETS["tiny"], on_stage=lambda i, stage, skipped: reached.append((stage.name, skipped)))
    assert reached == [(name, True) for name in STAGE_NAMES]
    report = out / "report.html"
    os.utime(report, (0, 0))
    reached.clear()
    reproduce(out, PRESETS["tiny"], "report", on_stage=lambda i, stage, skipped: reached.append((stage.name, skipped)))
    assert reached[-1] == ("report", False) and all(skipped for _, skipped in reached[:-1])
    assert report.stat().st_mtime > 0


def test_changed_settings_rerun_the_stage_and_what_reads_it(tiny_reproduction):
    out, _, _ = tiny_reproduction
    assert [s.name for s in dependents("cwp_rgbd")] == ["predictor_benchmark", "report"]
    assert [s.name for s in dependents("ten_cwp")] == ["nav_benchmark", "report"]
    reached: list[tuple[str, bool]] = []
    reproduce(
        out, replace(PRESETS["tiny"], report_episodes=1), on_stage=lambda i, s, skip: reached.append((s.name, skip))
    )
    assert [name for name, skipped in reached if not skipped] == ["report"]
    assert json.loads((out / RECORD_FILE).read_text())["stages"]["report"]["settings"] == {"episodes": 1}
    reproduce(out, PRESETS["tiny"])


def test_a_changed_output_reruns_its_stage(tiny_reproduction):
    out, record, _ = tiny_reproduction
    table = out / "tables/nav/table4.md"
    table.write_text("edited by hand\n")
    reached: list[tuple[str, bool]] = []
    reproduce(out, PRESETS["tiny"], on_stage=lambda i, stage, skipped: reached.append((stage.name, skipped)))
    assert [name for name, skipped in reached if not skipped] == ["nav_benchmark"]  # same tables: report kept
    assert file_digest(table) == record["stages"]["nav_benchmark"]["outputs"]["tables/nav/table4.md"]


def test_another_preset_or_seed_in_the_folder_is_refused(tiny_reproduction, capsys):
    out, _, _ = tiny_reproduction
    with pytest.raises(TrajwpError, match="seed 0 is there, 5 here"):
        reproduce(out, PRESETS["tiny"].with_seed(5))
    assert main(["reproduce", "--preset", "small", "--out", str(out)]) == 2
    assert "preset 'tiny' is there, 'small' here" in capsys.readouterr().err


def test_killed_in_a_stage_and_restarted_it_ends_with_the_same_tables(tiny_reproduction, tmp_path):
    reference, record, _ = tiny_reproduction
    out = tmp_path / "killed"
    shutil.copytree(reference, out)  # the stages before the navigator's are the reference's own
    marker = out / "models" / "ten" / "log.csv"  # the navigator's expert stage is done, DAgger under way
    marker.unlink()
    process = subprocess.Popen(
        [sys.executable, "-m", "trajwp.cli.main", "reproduce", "--preset", "tiny", "--out", str(out), "--from", "ten"],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.monotonic() + 300
        while not marker.is_file():
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "the navigator's first epoch never finished"
            time.sleep(0.05)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        process.stderr.close()
    killed = json.loads((out / RECORD_FILE).read_text())
    assert "cwp_rgbd" in killed["stages"] and "ten" not in killed["stages"]
    reached: list[tuple[str, bool]] = []
    resumed = reproduce(out, PRESETS["tiny"], on_stage=lambda i, stage, skipped: reached.append((stage.name, skipped)))
    assert dict(reached)["twp"] is True and dict(reached)["ten"] is False
    for name in TABLES:
        assert (out / name).read_text() == (reference / name).read_text(), name
    for stage in ("twp", "cwp_depth", "cwp_rgbd", "ten", "ten_no_trajectory", "ten_cwp"):
        weights = f"models/{stage}/model.safetensors"  # (config.json names the folders it was trained from)
        assert resumed["stages"][stage]["outputs"][weights] == record["stages"][stage]["outputs"][weights], stage
