"""``trajwp reproduce``: from nothing to the paper's tables and the report, one stage after another.

The stages, in order (``STAGE_NAMES``), each writing under the reproduction folder ``DIR``:

========================  =====================================================================
``dataset``               ``data/``: the benchmark (``trajwp dataset generate``)
``collect``               ``shards/train``, ``shards/val_unseen``: the TWP data (``trajwp collect``)
``twp``                   ``models/twp``: the Trajectory Waypoint Predictor
``cwp_depth``             ``models/cwp_depth``: the depth-only node-centric baseline (ETPNav's)
``cwp_rgbd``              ``models/cwp_rgbd``: the RGB-D node-centric baseline
``encoder``               ``models/encoder``: the navigator's view encoder (``trajwp train encoder``)
``ten``                   ``models/ten``: the navigator on the TWP (expert stage, then DAgger)
``ten_no_trajectory``     ``models/ten_no_trajectory``: w/o the trajectory embedding (Table 4's w/o TEN)
``ten_cwp``               ``models/ten_cwp``: the navigator on the depth-only CWP (Table 4's w/o TWP)
``predictor_benchmark``   ``tables/predictor``: Tables 1-2, the sampling and guidance tables, Figure 3
``nav_benchmark``         ``tables/nav``: Tables 3-4 and Figure 5, every evaluation a run folder
``report``                ``report.html``
========================  =====================================================================

``DIR/reproduce.json`` records the preset, the seed, the commit and, per finished stage, its settings,
the commit that ran it, its duration and the sha256 of its outputs. A stage is skipped when its record is there and its outputs
still have those checksums; otherwise it runs, and every stage resumes what a killed run left
(scenes, shards, epochs and episodes are its units). When a stage's settings
changed, it and the stages that read its outputs (``Stage.needs``, followed through) are cleared and
run again; so are those readers when a rerun stage's outputs come out different. ``start``
(``--from``) clears a stage and every later one first.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from trajwp.atomic import link_or_copy, write_bytes_atomic
from trajwp.data.dataset import SPLITS
from trajwp.errors import TrajwpError
from trajwp.pipeline import STAGE_NAMES
from trajwp.pipeline.presets import ReproducePreset
from trajwp.report.reproduction_record import RECORD_FILE, read_record
from trajwp.run_folder import file_digest, locked_run

logger = logging.getLogger(__name__)

RECORD_VERSION = 1

StageProgress = Callable[[int, int | None], None]


@dataclass(frozen=True)
class Stage:
    """One step of the reproduction.

    Attributes:
        name: its ``--from`` name.
        folders: what it owns under the reproduction folder (cleared by ``--from``).
        outputs: the files whose checksums the record keeps (relative paths).
        settings: the preset's parts it uses, as JSON.
        run: does (or resumes) the work.
        needs: the stages whose outputs it reads (rerun when theirs change).
    """

    name: str
    folders: tuple[str, ...]
    outputs: tuple[str, ...]
    settings: Callable[[ReproducePreset], dict[str, Any]]
    run: Callable[[Path, ReproducePreset, StageProgress], None]
    needs: tuple[str, ...] = ()


def _model_files(folder: str) -> tuple[str, ...]:
    return (f"{folder}/model.safetensors", f"{folder}/config.json")


# -- the stages ------------------------------------------------------------------------------------


def _run_dataset(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.data.dataset import generate_dataset, generated_with

    if generated_with(root / "data", preset.dataset):  # before, by this stage or by hand with the same settings
        return
    total = preset.dataset.train_scenes + preset.dataset.val_unseen_scenes
    generate_dataset(root / "data", preset.dataset, preset.workers, lambda n: progress(n, total))


def _run_collect(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.data.collect import collect

    for split in ("train", "val_unseen"):
        collect(root / "data", split, root / "shards" / split, preset.collect, preset.workers, False, progress)


def _predictor_stage(folder: str, kind: str, model: Callable[[ReproducePreset], Any], training: str) -> Stage:
    def run(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
        from trajwp.train.predictor_training import train_predictor

        train_predictor(
            kind,
            root / "shards" / "train",
            root / "models" / folder,
            model(preset),
            getattr(preset, training),
            root / "shards" / "val_unseen",
            resume=True,
            progress=lambda step, total, _losses: progress(step, total),
        )

    def settings(preset: ReproducePreset) -> dict[str, Any]:
        train = {k: v for k, v in asdict(getattr(preset, training)).items() if k != "checkpoint_every"}
        return {"model": asdict(model(preset)), "train": train}  # how often a run saves is not what it trains

    return Stage(folder, (f"models/{folder}",), _model_files(f"models/{folder}"), settings, run, ("collect",))


_WHERE_IT_RUNS = ("workers", "threads", "device")  # not what is trained: a resume may change them


def _navigator_variant(preset: ReproducePreset, name: str) -> tuple[Any, Any, str | None]:
    """(TEN config, agent config, CWP folder) of a navigator stage."""
    if name == "ten_no_trajectory":
        return replace(preset.ten, trajectory_embedding=False, trajectory_to_cell=False), preset.agent, None
    if name == "ten_cwp":
        return preset.ten, replace(preset.agent, candidates="cwp", guidance=False), "cwp_depth"
    return preset.ten, preset.agent, None


def _run_encoder(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.train.encoder_training import train_view_encoder

    train_view_encoder(
        root / "data",
        root / "models" / "encoder",
        preset.view_encoder,
        replace(preset.encoder_train, workers=preset.workers),
        resume=True,
        progress=lambda _stage, step, total, _losses: progress(step, total),
    )


def _encoder_settings(preset: ReproducePreset) -> dict[str, Any]:
    train = {k: v for k, v in asdict(preset.encoder_train).items() if k not in _WHERE_IT_RUNS}
    return {"model": asdict(preset.view_encoder), "train": train}


def _navigator_stage(name: str) -> Stage:
    def run(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
        from trajwp.train.navigator_training import train_navigator

        ten, agent, cwp = _navigator_variant(preset, name)
        out = root / "models" / name
        if name == "ten_no_trajectory":  # the teacher's cache does not depend on TEN: share the full agent's
            _link_files(root / "models" / "ten" / "cache" / "expert", out / "cache" / "expert")
        train_navigator(
            root / "data",
            out,
            root / "models" / "twp",
            ten,
            preset.ten_train,
            agent,
            root / "models" / cwp if cwp else None,
            resume=True,
            progress=lambda _stage, step, total, _losses: progress(step, total),
            view_encoder_checkpoint=root / "models" / "encoder" if agent.view_features == "encoder" else None,
        )

    def settings(preset: ReproducePreset) -> dict[str, Any]:
        ten, agent, cwp = _navigator_variant(preset, name)
        train = {k: v for k, v in asdict(preset.ten_train).items() if k not in _WHERE_IT_RUNS}
        return {"model": asdict(ten), "train": train, "agent": asdict(agent), "cwp": cwp}

    needs = ("dataset", "twp", "encoder", "cwp_depth") if name == "ten_cwp" else ("dataset", "twp", "encoder")
    return Stage(name, (f"models/{name}",), _model_files(f"models/{name}"), settings, run, needs)


def _link_files(source: Path, target: Path) -> None:
    """Hard-link (or copy) every file of ``source`` that ``target`` lacks."""
    if not source.is_dir():
        return
    target.mkdir(parents=True, exist_ok=True)
    for file in source.iterdir():
        if file.is_file() and not (target / file.name).exists():
            link_or_copy(file, target / file.name)


PREDICTOR_TABLES = ("table1.md", "table2.md", "guidance_steps.md", "sampling.md", "predictor_benchmark.json")
NAV_TABLES = ("table3.md", "table4.md", "nav_benchmark.json")
FIGURE3 = "figure3.png"


def _run_predictor_benchmark(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.eval.predictor_benchmark import predictor_benchmark
    from trajwp.viz.candidates import candidates_figure
    from trajwp.viz.topdown import save_figure

    models, out = root / "models", root / "tables" / "predictor"
    baselines = {
        "CWP depth-only (ETPNav)": (models / "cwp_depth", "ETPNav (CWP, depth)"),
        "CWP RGB-D (RecBERT / SmartWay)": (models / "cwp_rgbd", "SmartWay (CWP, RGB-D)"),
    }
    shards = root / "shards" / "val_unseen"
    predictor_benchmark(shards, out, models / "twp", baselines, None, preset.predictor_samples, progress)
    scene_id = json.loads((root / "data" / "dataset.json").read_text())["scenes"]["val_unseen"][0]
    scene = Path(scene_id).parent.name  # scenes/apt_0061/scene.glb -> the shard apt_0061
    save_figure(candidates_figure(shards, scene, models / "twp", models / "cwp_depth"), out / FIGURE3)


def _run_nav_benchmark(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.eval.nav_benchmark import nav_benchmark

    models = root / "models"
    agents = {
        "twp": str(models / "ten"),
        "twp-no-ten": str(models / "ten_no_trajectory"),
        "twp-no-guidance": str(models / "ten"),
        "cwp": str(models / "ten_cwp"),
    }
    nav_benchmark(
        root / "data",
        root / "tables" / "nav",
        agents,
        preset.nav_episodes,
        preset.workers,
        preset.nav_resolution,
        preset.sweep,
        progress,
        sweep_episodes=preset.sweep_episodes,
    )


def _run_report(root: Path, preset: ReproducePreset, progress: StageProgress) -> None:
    from trajwp.report.html_report import write_report

    write_report(root, root / "report.html", episodes=preset.report_episodes)
    progress(1, 1)


STAGES: tuple[Stage, ...] = (
    Stage(
        "dataset",
        ("data",),
        ("data/dataset.json", *(f"data/{s}/{s}{suffix}.json.gz" for s in SPLITS for suffix in ("", "_gt"))),
        lambda p: asdict(p.dataset),
        _run_dataset,
    ),
    Stage(
        "collect",
        ("shards",),
        ("shards/train/index.json", "shards/val_unseen/index.json"),
        lambda p: p.collect.to_json(),
        _run_collect,
        ("dataset",),
    ),
    _predictor_stage("twp", "twp", lambda p: p.twp, "twp_train"),
    _predictor_stage("cwp_depth", "cwp", lambda p: p.cwp_depth, "cwp_train"),
    _predictor_stage("cwp_rgbd", "cwp", lambda p: p.cwp_rgbd, "cwp_train"),
    Stage(
        "encoder",
        ("models/encoder",),
        _model_files("models/encoder"),
        _encoder_settings,
        _run_encoder,
        ("dataset",),
    ),
    _navigator_stage("ten"),
    _navigator_stage("ten_no_trajectory"),
    _navigator_stage("ten_cwp"),
    Stage(
        "predictor_benchmark",
        ("tables/predictor",),
        tuple(f"tables/predictor/{name}" for name in (*PREDICTOR_TABLES, FIGURE3)),
        lambda p: {"samples": p.predictor_samples},
        _run_predictor_benchmark,
        ("dataset", "collect", "twp", "cwp_depth", "cwp_rgbd"),
    ),
    Stage(
        "nav_benchmark",
        ("tables/nav",),
        tuple(f"tables/nav/{name}" for name in NAV_TABLES),
        lambda p: {
            "episodes": p.nav_episodes,
            "spread": True,
            "resolution": p.nav_resolution,
            "sweep": list(p.sweep),
            "sweep_episodes": p.sweep_episodes,
        },
        _run_nav_benchmark,
        ("dataset", "ten", "ten_no_trajectory", "ten_cwp"),
    ),
    Stage(
        "report",
        ("report.html",),
        ("report.html",),
        lambda p: {"episodes": p.report_episodes},
        _run_report,
        ("dataset", "predictor_benchmark", "nav_benchmark"),
    ),
)


# -- the record ------------------------------------------------------------------------------------


def _git(*args: str) -> str | None:
    try:
        result = subprocess.run(
            ["git", *args], cwd=Path(__file__).parents[1], capture_output=True, text=True, timeout=10, check=False
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return result.stdout.strip() if result.returncode == 0 else None


def source_commit() -> str | None:
    """The git commit trajwp was imported from, ``+dirty`` when its source has uncommitted changes (None
    outside a git checkout)."""
    commit = _git("rev-parse", "HEAD")
    if not commit:
        return None
    return commit + ("+dirty" if _git("status", "--porcelain", "--untracked-files=no", "--", ".") else "")


def _write_record(root: Path, record: dict[str, Any]) -> None:
    write_bytes_atomic(root / RECORD_FILE, json.dumps(record, indent=1).encode())


def output_checksums(root: Path, stage: Stage) -> dict[str, str | None]:
    """sha256 of each of a stage's outputs (None for one that is missing)."""
    return {name: file_digest(root / name) if (root / name).is_file() else None for name in stage.outputs}


def _is_complete(root: Path, stage: Stage, entry: dict[str, Any] | None, preset: ReproducePreset) -> bool:
    if not entry or entry.get("settings") != _settings(stage, preset):
        return False
    outputs = entry.get("outputs") or {}
    return set(outputs) == set(stage.outputs) and output_checksums(root, stage) == outputs


def _settings(stage: Stage, preset: ReproducePreset) -> dict[str, Any]:
    return json.loads(json.dumps(stage.settings(preset)))  # tuples as lists, as the record reads back


def dependents(name: str) -> tuple[Stage, ...]:
    """The stages that read ``name``'s outputs, directly or through others, in order."""
    changed, found = {name}, []
    for stage in STAGES:
        if changed.intersection(stage.needs):
            changed.add(stage.name)
            found.append(stage)
    return tuple(found)


def _clear(root: Path, stages: tuple[Stage, ...], record: dict[str, Any]) -> None:
    for stage in stages:
        record["stages"].pop(stage.name, None)
        for name in stage.folders:
            path = root / name
            if path.is_dir():
                shutil.rmtree(path)
            elif path.exists():
                path.unlink()


def reproduce(
    root: str | os.PathLike[str],
    preset: ReproducePreset,
    start: str | None = None,
    stage_progress: Callable[[Stage], StageProgress] | None = None,
    on_stage: Callable[[int, Stage, bool], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the reproduction in ``root``; returns its record.

    Args:
        preset: the recipe (its seed included).
        start: rerun from this stage (its outputs and every later stage's are removed first).
        stage_progress: gives each stage's progress callback, called with (done, total).
        on_stage: called with (index, stage, skipped) as each stage is reached.

    Raises:
        TrajwpError: an unknown ``start``; ``root`` holds a reproduction of another preset or seed.
        RunFolderError: another process is reproducing into ``root``.
    """
    if start is not None and start not in STAGE_NAMES:
        raise TrajwpError(f"--from {start!r}: not a stage (stages: {', '.join(STAGE_NAMES)})")
    with locked_run(root, "reproduce") as folder:
        record = read_record(folder)
        if record is None:
            record = {"format": RECORD_VERSION, "preset": preset.name, "seed": preset.seed, "stages": {}}
        for key, value in (("preset", preset.name), ("seed", preset.seed)):
            if record.get(key) != value:
                raise TrajwpError(
                    f"{folder / RECORD_FILE}: a reproduction with {key} {record.get(key)!r} is there, {value!r} here;"
                    " use another --out"
                )
        record["commit"] = source_commit()
        if start is not None:
            _clear(folder, STAGES[STAGE_NAMES.index(start) :], record)
            _write_record(folder, record)
        for index, stage in enumerate(STAGES):
            entry = record["stages"].get(stage.name)
            skipped = _is_complete(folder, stage, entry, preset)
            if on_stage:
                on_stage(index, stage, skipped)
            if skipped:
                continue
            if entry and entry.get("settings") != _settings(stage, preset):  # another recipe: start it again
                logger.info("stage %s: its settings changed; its outputs and its dependents' are cleared", stage.name)
                _clear(folder, (stage, *dependents(stage.name)), record)
                _write_record(folder, record)
                entry = None
            before = (entry or {}).get("outputs")
            started = time.perf_counter()
            began = datetime.now(timezone.utc).isoformat(timespec="seconds")
            logger.info("stage %s: running", stage.name)
            stage.run(folder, preset, stage_progress(stage) if stage_progress else lambda done, total: None)
            outputs = output_checksums(folder, stage)
            missing = [name for name, digest in outputs.items() if digest is None]
            if missing:
                raise TrajwpError(f"stage {stage.name}: finished without writing {', '.join(missing)}")
            if before and before != outputs:  # new inputs for the stages that read them
                _clear(folder, dependents(stage.name), record)
            record["stages"][stage.name] = {
                "settings": _settings(stage, preset),
                "seed": preset.seed,
                "commit": record["commit"],
                "started": began,
                "seconds": round(time.perf_counter() - started, 1),
                "outputs": outputs,
            }
            _write_record(folder, record)
        return record


__all__ = [
    "STAGES",
    "STAGE_NAMES",
    "Stage",
    "dependents",
    "output_checksums",
    "reproduce",
]
