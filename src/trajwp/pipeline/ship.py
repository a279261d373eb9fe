"""Writing a set of shipped checkpoints: a finished reproduction (``trajwp ship --run``), trained
navigators and their benchmark (``trajwp ship --navigator``) or trained predictors
(``benchmarks/large.sh``) become a folder of the layout :mod:`trajwp.models.shipped` reads."""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from trajwp.atomic import remove_orphaned_temp_files, write_bytes_atomic
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import CONFIG_FILE
from trajwp.models.shipped import AGENT_MODELS, MODELS, PROVENANCE_FILE, SHIPPED_DIR
from trajwp.models.weights import WEIGHTS_FILE
from trajwp.nav.navigator_checkpoint import VOCAB_FILE
from trajwp.nav.navigator_ensemble import SOURCES_FIELD, member_folders, weights_digests

SHIPPED_TABLES = ("predictor", "nav")


def _copy_weights(source: Path, target: Path, half: bool) -> None:
    from safetensors.torch import load_file, save_file

    target.mkdir(parents=True, exist_ok=True)
    if not half:
        shutil.copy2(source / WEIGHTS_FILE, target / WEIGHTS_FILE)
        return
    tensors = load_file(str(source / WEIGHTS_FILE))
    halved = {k: v.half() if v.is_floating_point() else v for k, v in tensors.items()}
    tmp = target / f".{WEIGHTS_FILE}.tmp"
    save_file(halved, str(tmp))
    os.replace(tmp, target / WEIGHTS_FILE)


def _shipped_config(source: Path) -> dict[str, Any]:
    """A checkpoint's config with the folders it names made relative to the shipped folder."""
    data = json.loads((source / CONFIG_FILE).read_text())
    for key in ("twp", "cwp", "view_encoder"):
        if data.get(key):
            data[key] = f"../{Path(data[key]).name}"
    data.pop("shards", None)  # where it was trained: only a path on the training machine
    data.pop(SOURCES_FIELD, None)  # where an ensemble's members were copied from: the same
    return data


def _staging_pattern(target: Path) -> str:
    return rf"\.{re.escape(target.name)}\.(?P<pid>\d+)\.ship-tmp"


def _staging_folder(target: Path) -> Path:
    """A new folder beside ``target`` to build it in (swapped in by :func:`_replace_folder`), named by
    this process; those of a ``ship`` killed before its swap are removed first."""
    remove_orphaned_temp_files(target.parent, _staging_pattern(target), folders=True)
    staging = target.with_name(f".{target.name}.{os.getpid()}.ship-tmp")
    if staging.exists():  # this process's own, from an earlier call
        shutil.rmtree(staging)
    return staging


def written_by_ship(folder: Path) -> bool:
    """Whether ``folder`` holds the ``PROVENANCE.json`` that ``ship`` writes (its marker)."""
    try:
        provenance = json.loads((Path(folder) / PROVENANCE_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(provenance, dict) and "shipped" in provenance and "precision" in provenance


def check_ship_target(target: str | os.PathLike[str], what: str = "--to") -> Path:
    """``target`` as a folder ``ship`` may write: missing, empty, or one it wrote before (which it
    replaces); anything else is refused, and nothing in it touched.

    Raises:
        TrajwpError: ``target`` is a file, or a folder of other things (a home folder, a project).
    """
    given = Path(target)
    target = Path(os.path.abspath(given))
    if target.exists() and not target.is_dir():
        raise TrajwpError(f"{what} {given}: is a file, not a folder (nothing was written)")
    if target.is_dir() and any(target.iterdir()) and not written_by_ship(target):
        raise TrajwpError(
            f"{what} {given}: a folder that 'trajwp ship' did not write (it is not empty and has no "
            f"{PROVENANCE_FILE} of ship's); ship writes only into a new or empty folder, or one it wrote before "
            "(nothing was touched)"
        )
    existing = next(folder for folder in target.parents if folder.exists())  # where it is made or renamed
    if not os.access(existing, os.W_OK | os.X_OK):
        raise TrajwpError(f"{what} {given}: its folder {existing} is not writable (nothing was written)")
    return target


@contextmanager
def _staged(target: Path) -> Iterator[Path]:
    """The staging folder of ``target`` for the block; removed, with whatever is in it, if the block
    fails or is interrupted (a refusal or an error leaves no temporary file)."""
    staging = _staging_folder(target)
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _ship_model(source: Path, target: Path, half: bool = False) -> str:
    """Copy a checkpoint's weights (a navigator ensemble's members' too) and its shipped config into
    ``target``; the sha256 of its float32 weights."""
    from trajwp.run_folder import file_digest

    _copy_weights(source, target, half)
    config = _shipped_config(source)
    for member in member_folders(source, config):
        copied = target / member.relative_to(source)
        _copy_weights(member, copied, half)
        shutil.copy2(member / CONFIG_FILE, copied / CONFIG_FILE)
    write_bytes_atomic(target / CONFIG_FILE, json.dumps(config, indent=1).encode())
    if (source / VOCAB_FILE).is_file():  # a navigator's own vocabulary
        shutil.copy2(source / VOCAB_FILE, target / VOCAB_FILE)
    return file_digest(source / WEIGHTS_FILE)


def _copy_tables(source: Path, target: Path) -> None:
    """A benchmark folder's tables, figures and JSON (``.md``, ``.png``, ``.json``)."""
    target.mkdir(parents=True)
    for file in sorted(source.iterdir()):
        if file.is_file() and file.suffix in (".md", ".png", ".json"):
            shutil.copy2(file, target / file.name)


def ship_reproduction(
    run: str | os.PathLike[str], target: str | os.PathLike[str] = SHIPPED_DIR, half: bool = False
) -> dict[str, Any]:
    """Write the models, tables and provenance of a finished reproduction as the shipped checkpoints.

    Args:
        half: store the weights in float16 (half the size). The small preset's are stored in float32:
            in float16 the full agent's SR on the 48 benchmark episodes moved from 41.7 % to 29.2 %.

    Raises:
        TrajwpError: ``target`` is not a folder ship may write (:func:`check_ship_target`), or ``run`` is
            not a finished reproduction (the first stage not finished, or whose outputs are missing or
            changed since, named). Nothing is left behind: no staging folder, no temporary file.
    """
    from trajwp.sim.episodes import read_split

    run, target = Path(run), check_ship_target(target)
    record = _finished_reproduction(run)
    with _staged(target) as staging:
        shipped = (*MODELS, *(["encoder"] if (run / "models" / "encoder" / CONFIG_FILE).is_file() else []))
        sources = {name: _ship_model(run / "models" / name, staging / name, half) for name in shipped}
        for table in SHIPPED_TABLES:
            _copy_tables(run / "tables" / table, staging / "tables" / table)
        vocab = read_split(run / "data" / "train" / "train.json.gz").vocab
        write_bytes_atomic(staging / VOCAB_FILE, json.dumps({"word_list": vocab.word_list}).encode())
        provenance = {
            "preset": record.get("preset"),
            "seed": record.get("seed"),
            "commit": record.get("commit"),
            "shipped": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "precision": "float16 (trained in float32)" if half else "float32",
            "float32_sha256": sources,
            "stages": {
                name: {k: v for k, v in entry.items() if k != "outputs"} for name, entry in record["stages"].items()
            },
        }
        write_bytes_atomic(staging / PROVENANCE_FILE, json.dumps(provenance, indent=1).encode())
        # what ship writes is replaced; anything else there (another set of shipped predictors) stays
        _replace_folder(
            staging,
            target,
            keep=lambda entry: entry.name not in (*MODELS, "encoder", "tables", VOCAB_FILE, PROVENANCE_FILE),
        )
    return provenance


SHIPPED_STAGES = ("dataset", *MODELS, "predictor_benchmark", "nav_benchmark")  # what ship_reproduction reads


def _finished_reproduction(run: Path) -> dict[str, Any]:
    """The record of a reproduction whose stages that ship reads are finished, their outputs there and
    unchanged since.

    Raises:
        TrajwpError: no record, a stage not finished (the first named), or an output missing or changed.
    """
    from trajwp.pipeline.reproduce import STAGES, output_checksums
    from trajwp.report.reproduction_record import read_record

    record = read_record(run)
    if record is None:
        raise TrajwpError(f"--run {run}: not a reproduction (no reproduce.json)")
    for stage in STAGES:
        if stage.name not in SHIPPED_STAGES:
            continue
        entry = record["stages"].get(stage.name)
        if not isinstance(entry, dict):
            raise TrajwpError(
                f"--run {run}: the reproduction has not finished stage {stage.name!r} (ship needs "
                f"{', '.join(SHIPPED_STAGES)}); 'trajwp reproduce --out {run}' with its preset finishes it"
            )
        found = output_checksums(run, stage)
        for name, digest in found.items():
            if digest is None:
                raise TrajwpError(f"--run {run}: stage {stage.name!r}'s output {name} is missing")
            if digest != (entry.get("outputs") or {}).get(name):
                raise TrajwpError(
                    f"--run {run}: stage {stage.name!r}'s output {name} changed since the stage ran (its sha256 in "
                    "reproduce.json differs); rerun the reproduction to ship what it made"
                )
    return record


def _replace_folder(staging: Path, target: Path, keep: Callable[[Path], bool] = lambda _: False) -> None:
    """Swap ``staging`` in for ``target`` (one that :func:`check_ship_target` allowed), carrying over the
    entries of ``target`` that ``keep`` names (another set of shipped predictors under the
    reproduction's). The old folder is moved aside first and removed last: an error on the way leaves
    the old entries in ``.NAME.<pid>.ship-old`` beside it, never deleted."""
    if not target.exists():
        os.replace(staging, target)
        return
    old = target.with_name(f".{target.name}.{os.getpid()}.ship-old")
    os.replace(target, old)
    try:
        os.replace(staging, target)
    except BaseException:
        os.replace(old, target)
        raise
    for entry in sorted(old.iterdir()):
        if keep(entry):
            os.replace(entry, target / entry.name)
    shutil.rmtree(old)


def ship_predictors(
    runs: dict[str, str | os.PathLike[str]],
    tables: dict[str, str | os.PathLike[str]],
    target: str | os.PathLike[str],
    provenance: dict[str, Any],
) -> dict[str, Any]:
    """Write trained predictors (``trajwp train twp`` run folders) and their benchmark tables as a set
    of shipped checkpoints (``target/NAME``, loaded as ``shipped:SET/NAME``), in float32, with
    ``provenance`` (how they were trained) and each run's log and weights' sha256 in ``PROVENANCE.json``.

    Raises:
        TrajwpError: a run folder that holds no finished predictor.
    """
    from trajwp.models.checkpoint import read_checkpoint_config
    from trajwp.train.run_files import LOG_FILE

    target = check_ship_target(target, "ship_predictors target")
    record: dict[str, Any] = {}
    with _staged(target) as staging:
        for name, run in runs.items():
            run = Path(run)
            config = read_checkpoint_config(run)
            if config["model"] not in ("twp", "cwp") or "step" in config or "train" not in config:
                raise TrajwpError(
                    f"{run}: not a finished 'trajwp train twp' run (its config.json: {run / CONFIG_FILE})"
                )
            log = (run / LOG_FILE).read_text() if (run / LOG_FILE).is_file() else ""
            record[name] = {"float32_sha256": _ship_model(run, staging / name), "train": config["train"], "log": log}
        for name, folder in tables.items():
            _copy_tables(Path(folder), staging / "tables" / name)
        shipped = datetime.now(timezone.utc).isoformat(timespec="seconds")
        provenance = provenance | {"shipped": shipped, "precision": "float32", "models": record}
        write_bytes_atomic(staging / PROVENANCE_FILE, json.dumps(provenance, indent=1).encode())
        # the set is replaced as a whole (its old checkpoints too); other things there stay
        _replace_folder(
            staging,
            target,
            keep=lambda entry: entry.name not in ("tables", PROVENANCE_FILE) and not (entry / WEIGHTS_FILE).is_file(),
        )
    return provenance


NAVIGATOR_AGENTS = {agent: name for agent, name in AGENT_MODELS.items() if agent != "twp-no-guidance"}
NAV_BENCHMARK_FILE = "nav_benchmark.json"


def _navigator_config(agent: str, folder: Path, target: Path) -> dict[str, Any]:
    """The config of a trained navigator that may ship as ``agent``'s, its predictors and view encoder
    being the ones of the set at ``target`` (a shipped navigator names them as ``../NAME``).

    Raises:
        TrajwpError: an agent that has no navigator of its own, a folder that is not a trained TEN, or a
            predictor / view encoder whose weights are not the set's of that name (both named).
    """
    from trajwp.models.checkpoint import read_checkpoint_config
    from trajwp.run_folder import file_digest

    if agent not in NAVIGATOR_AGENTS:
        raise TrajwpError(
            f"--navigator {agent}={folder}: {agent!r} has no navigator of its own to ship (one of "
            f"{', '.join(NAVIGATOR_AGENTS)}; twp-no-guidance is the twp navigator without guidance)"
        )
    config = read_checkpoint_config(folder)
    if config["model"] != "ten" or "train" not in config or "agent" not in config:
        raise TrajwpError(
            f"--navigator {agent}={folder}: not a trained 'trajwp train ten' navigator ({folder / CONFIG_FILE})"
        )
    for key in ("twp", "cwp", "view_encoder"):
        if not config.get(key):
            continue
        used = Path(config[key]) if Path(config[key]).is_absolute() else folder / config[key]  # ../twp: beside it
        shipped = target / used.name
        if file_digest(used / WEIGHTS_FILE) != file_digest(shipped / WEIGHTS_FILE):
            raise TrajwpError(
                f"--navigator {agent}={folder}: its {key} ({used}) is not the {used.name!r} of {target} (the "
                f"weights' sha256 differ or one is missing); a shipped navigator reads ../{used.name}, so it ships "
                "only beside the checkpoints it was trained on"
            )
    return config


def _check_benchmark(tables: Path, navigators: dict[str, Path]) -> dict[str, Any]:
    """The ``trajwp benchmark nav`` record of ``tables``, every agent of it run with the navigators given.

    Raises:
        TrajwpError: no record, a navigator given that the benchmark did not run, an agent of the benchmark
            without its navigator among those given, or one run with other weights (a table that would ship
            beside navigators it does not describe).
    """
    try:
        record = json.loads((tables / NAV_BENCHMARK_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise TrajwpError(
            f"--nav-tables {tables}: no readable {NAV_BENCHMARK_FILE} of 'trajwp benchmark nav' ({exc})"
        ) from exc
    benchmarked = record.get("agents", {})
    for agent, folder in navigators.items():
        if agent not in benchmarked:
            raise TrajwpError(
                f"--nav-tables {tables}: has no {agent!r} rows, and --navigator {agent}={folder} would ship"
            )
    for agent, folder in benchmarked.items():
        own = "twp" if agent == "twp-no-guidance" else agent
        if own not in navigators:
            raise TrajwpError(
                f"--nav-tables {tables}: its {agent!r} rows were run with {folder}, and no --navigator {own}=RUN "
                "is shipped with them"
            )
        if weights_digests(folder) != weights_digests(navigators[own]):
            raise TrajwpError(
                f"--nav-tables {tables}: its {agent!r} rows were run with {folder}, whose weights are not those of "
                f"--navigator {own}={navigators[own]} (an ensemble's members' included)"
            )
    return record


def _training_log(folder: Path) -> str:
    """The ``log.csv`` of the run a navigator came from (``RUN`` or one of its ``RUN/stages/NAME``)."""
    from trajwp.train.run_files import LOG_FILE

    for run in [folder, folder.parent.parent] if folder.parent.name == "stages" else [folder]:
        if (run / LOG_FILE).is_file():
            return (run / LOG_FILE).read_text()
    return ""


def ship_navigators(
    navigators: dict[str, str | os.PathLike[str]],
    tables: str | os.PathLike[str],
    target: str | os.PathLike[str] = SHIPPED_DIR,
) -> dict[str, Any]:
    """Replace a shipped set's navigators and its navigation tables with trained ones.

    Args:
        navigators: agent (``twp``, ``twp-no-ten``, ``cwp``) -> a ``trajwp train ten`` run folder or one
            of its ``stages/NAME``; each must have been trained on the set's own TWP, CWP and view encoder.
        tables: a ``trajwp benchmark nav`` folder whose every run used these navigators (``tables/nav``).
        target: a set ``ship`` wrote (its ``PROVENANCE.json``), whose predictors and encoder stay.

    Returns:
        The new provenance: each navigator's float32 sha256 and, under ``stages``, its model, training
        and acting settings, the sha256 of the train split it learned from, its training log, the commit
        that ships it and when.

    Raises:
        TrajwpError: ``target`` is not a set ship wrote, or a navigator or the tables do not belong together
            (:func:`_navigator_config`, :func:`_check_benchmark`). Nothing is written then.
    """
    from trajwp.pipeline.reproduce import source_commit

    target = check_ship_target(target)
    if not written_by_ship(target):
        raise TrajwpError(f"--to {target}: not a set of shipped checkpoints ('trajwp ship --run' writes one first)")
    folders = {agent: Path(folder) for agent, folder in navigators.items()}
    configs = {agent: _navigator_config(agent, folder, target) for agent, folder in folders.items()}
    tables = Path(tables)
    benchmark = _check_benchmark(tables, folders)
    provenance = json.loads((target / PROVENANCE_FILE).read_text())
    shipped = datetime.now(timezone.utc).isoformat(timespec="seconds")
    commit = source_commit()
    with _staged(target) as staging:
        for agent, folder in folders.items():
            name = NAVIGATOR_AGENTS[agent]
            provenance["float32_sha256"][name] = _ship_model(folder, staging / name)
            config = configs[agent]
            provenance["stages"][name] = {
                "settings": {"model": config["config"], "train": config["train"], "agent": config["agent"]},
                "train_split_sha256": config.get("train_split_sha256"),  # None: trained before navigators kept it
                "commit": commit,
                "shipped": shipped,
                "log": _training_log(folder),
            }
        _copy_tables(tables, staging / "tables" / "nav")
        benchmark["agents"] = {agent: f"shipped:{AGENT_MODELS[agent]}" for agent in benchmark.get("agents", {})}
        write_bytes_atomic(staging / "tables" / "nav" / NAV_BENCHMARK_FILE, json.dumps(benchmark, indent=1).encode())
        if (target / "tables" / "predictor").is_dir():
            shutil.copytree(target / "tables" / "predictor", staging / "tables" / "predictor")
        provenance["stages"]["nav_benchmark"] = {
            "settings": {k: benchmark.get(k) for k in ("episodes", "sweep_episodes", "episodes_spread")},
            "commit": commit,
            "shipped": shipped,
        }
        write_bytes_atomic(staging / PROVENANCE_FILE, json.dumps(provenance, indent=1).encode())
        replaced = {NAVIGATOR_AGENTS[agent] for agent in folders}
        _replace_folder(staging, target, keep=lambda entry: entry.name not in (*replaced, "tables", PROVENANCE_FILE))
    return provenance


__all__ = ["NAVIGATOR_AGENTS", "check_ship_target", "ship_navigators", "ship_predictors", "ship_reproduction"]
