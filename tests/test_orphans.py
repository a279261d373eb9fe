"""``kill -9`` of a command with worker processes: no worker outlives it, and the run resumes cleanly."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tiny_configs import TINY_RUN, TINY_TWP
from trajwp.models.checkpoint import save_checkpoint
from trajwp.models.twp import TWP
from trajwp.processes import descendant_pids

pytestmark = [pytest.mark.slow, pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")]


def _processes() -> dict[int, tuple[int, int, str]]:
    """pid -> (parent pid, session id, state) of every process (the killed parent's own state is read
    after it is reaped)."""
    table = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        table[int(entry.name)] = (int(fields[1]), int(fields[3]), fields[0])
    return table


def _kill_with_workers(argv: list[str], workers: int = 2, timeout: float = 120.0, marker: bytes = b"") -> None:
    """Start ``trajwp argv`` in a session of its own, wait for ``workers`` processes below it (whose
    command line holds ``marker``), ``kill -9`` it, and assert that every process started below it is
    gone within a few seconds."""
    process = subprocess.Popen(
        [sys.executable, "-m", "trajwp.cli.main", *argv],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    started: list[int] = []
    try:
        deadline = time.monotonic() + timeout
        while len([p for p in descendant_pids(process.pid) if marker in _command_line(p)]) < workers:
            assert process.poll() is None, process.stderr.read().decode()
            assert time.monotonic() < deadline, "the workers never started"
            time.sleep(0.2)
        time.sleep(1.0)  # let them get to work
        started = descendant_pids(process.pid)
        os.kill(process.pid, signal.SIGKILL)
        process.wait()
        deadline = time.monotonic() + 5.0
        while _alive(started) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _alive(started) == [], "processes outlived their parent"
    finally:
        for pid in _alive(started):
            os.kill(pid, signal.SIGKILL)
        process.stderr.close()


def _command_line(pid: int) -> bytes:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return b""


def _alive(pids: list[int]) -> list[int]:
    states = _processes()
    return [pid for pid in pids if pid in states and states[pid][2] != "Z"]


def test_eval_nav_workers_die_with_it_and_the_run_resumes(small_dataset, tmp_path):
    data, out = str(small_dataset[0]), tmp_path / "run"
    argv = ["eval", "nav", "--data", data, "--split", "val_unseen", "--agent", "random", "--resolution", "32"]
    argv += ["--episodes", "4", "--out", str(out)]
    _kill_with_workers([*argv, "--workers", "2"])
    finished = subprocess.run(
        [sys.executable, "-m", "trajwp.cli.main", *argv, "--workers", "1", "--json"], capture_output=True, text=True
    )
    assert finished.returncode == 0, finished.stderr  # the lock died with the killed run
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted(r["episode_id"] for r in rows) == sorted({r["episode_id"] for r in rows})  # no duplicates
    assert json.loads(finished.stdout)["episodes"] == 4


def test_collect_workers_die_with_it(small_dataset, tmp_path):
    argv = ["collect", "--data", str(small_dataset[0]), "--split", "train", "--out", str(tmp_path / "shards")]
    _kill_with_workers([*argv, "--workers", "2", "--resolution", "32", "--demo-sources", "2"])


def test_train_ten_rollout_workers_die_with_it(small_dataset, tmp_path):
    save_checkpoint(tmp_path / "twp", "twp", TWP(TINY_TWP))
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(TINY_RUN))
    argv = ["train", "ten", "--data", str(small_dataset[0]), "--twp", str(tmp_path / "twp"), "--config", str(config)]
    _kill_with_workers([*argv, "--episodes", "4", "--workers", "2", "--out", str(tmp_path / "run")])


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (the 'ray' extra)")
def test_collect_ray_processes_die_with_it(small_dataset, tmp_path):
    argv = ["collect", "--data", str(small_dataset[0]), "--split", "train", "--out", str(tmp_path / "shards")]
    argv += ["--ray", "--workers", "2", "--resolution", "32", "--demo-sources", "2"]
    _kill_with_workers(argv, marker=b"ray::collect_scene_shard")


_SLOW_PARENT = """
import sys, time
sys.path.insert(0, sys.argv[1])
from trajwp.processes import worker_pool
import os, slow_to_import
os.environ["SLOW_IMPORT"] = "1"
pool = worker_pool(2, slow_to_import.initialise)
futures = [pool.submit(time.sleep, 0) for _ in range(2)]
time.sleep(600)
"""


def test_a_worker_is_tied_to_its_parent_before_it_imports_anything_heavy(tmp_path):
    """The pool's initializer lives in a module that takes a minute to import (as torch and trajwp's
    rollout modules take seconds on a busy machine): a parent killed while its workers import it must
    take them along at once, not when the import ends."""
    (tmp_path / "slow_to_import.py").write_text(
        "import os, time\n"
        "if os.environ.get('SLOW_IMPORT') == '1':  # in the workers only: set after the parent's import\n"
        "    time.sleep(60)\n"
        "def initialise():\n    pass\n"
    )
    parent = subprocess.Popen(
        [sys.executable, "-c", _SLOW_PARENT, str(tmp_path)],
        start_new_session=True,
        stderr=subprocess.DEVNULL,
    )
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 60.0
        while len(workers) < 2:  # the spawned workers (the resource tracker has no multiprocessing.spawn)
            assert parent.poll() is None and time.monotonic() < deadline, "the workers never started"
            workers = [p for p in descendant_pids(parent.pid) if b"spawn_main" in _command_line(p)]
            time.sleep(0.1)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 15.0  # a quarter of the import they are stuck in
        while _alive(workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _alive(workers) == [], "workers outlived their parent while importing their initializer"
    finally:
        for pid in _alive(workers):
            os.kill(pid, signal.SIGKILL)
