"""Pieces every subcommand shares: scene arguments, JSON output, progress bars."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

from trajwp.errors import MAX_SEED
from trajwp.sim.scene_io import UP_AXES


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def seed_value(text: str) -> int:
    """An argparse type: a random seed in [0, 2**32 - 1] (what numpy's generators take)."""
    value = int_at_least(0)(text)
    if value > MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_SEED}, got {value}")
    return value


def resolution_value(text: str) -> int:
    """An argparse type: an image side in [1, MAX_RESOLUTION] pixels."""
    from trajwp.sim.config import MAX_RESOLUTION

    value = int_at_least(1)(text)
    if value > MAX_RESOLUTION:
        raise argparse.ArgumentTypeError(f"must be <= {MAX_RESOLUTION} pixels, got {value}")
    return value


def finite_float(low: float = -math.inf, high: float = math.inf) -> Callable[[str], float]:
    """An argparse type: a finite number in [low, high] (NaN and infinities refused)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in [{low:g}, {high:g}], got {value:g}")
        return value

    parse.__name__ = "finite number"
    return parse


HEADING_HELP = "heading in degrees, a Habitat yaw: 0 faces -z, positive turns left (counter-clockwise seen from above)"


def named_runs(items: list[str], option: str, names: tuple[str, ...] | None = None) -> dict[str, str]:
    """``NAME=RUN`` arguments as {name: run}, each name once (and one of ``names`` where given).

    Raises:
        TrajwpError: an item without ``=``, an empty name or run, a name given twice or not allowed.
    """
    from trajwp.errors import TrajwpError

    runs: dict[str, str] = {}
    allowed = f" with NAME one of {', '.join(names)}" if names else ""
    for item in items:
        name, sep, run = item.partition("=")
        if not sep or not name or not run or name in runs or (names and name not in names):
            raise TrajwpError(f"{option} {item!r}: expected NAME=RUN{allowed}, each name once")
        runs[name] = run
    return runs


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """SCENE plus how to read a mesh file."""
    parser.add_argument(
        "scene",
        metavar="SCENE",
        help="a generated scene folder (scene.glb + scene.json) or any .glb/.gltf/.obj/.ply mesh",
    )
    parser.add_argument(
        "--up",
        choices=UP_AXES,
        default="y",
        help="the mesh file's up axis (glTF is y-up; MP3D/HM3D scans are z-up)",
    )
    parser.add_argument(
        "--floor-height", type=finite_float(), default=None, help="floor y in metres (default: estimated)"
    )


def add_style_arguments(parser: argparse.ArgumentParser) -> None:
    """The procedural apartments' style and clutter."""
    from trajwp.world.procedural import STYLES

    parser.add_argument(
        "--style",
        choices=STYLES,
        default="cluttered",
        help="scene style: cluttered (default; yawed and round furniture, low partitions, MP3D-like) or clean "
        "(axis-aligned boxes: the first benchmark)",
    )
    parser.add_argument(
        "--clutter-density",
        type=finite_float(0.0, 1.0),
        default=0.5,
        help="0-1, floor clutter of cluttered scenes (default 0.5)",
    )


def apartment_config(args: argparse.Namespace):
    """The :class:`ApartmentConfig` of ``--style`` / ``--clutter-density``."""
    from trajwp.world.procedural import ApartmentConfig

    return ApartmentConfig.preset(args.style, args.clutter_density)


def add_output_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def add_snap_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--snap",
        action="store_true",
        help="move positions off the navigable space to the nearest navigable point",
    )


def to_jsonable(value: Any) -> Any:
    """numpy values and non-finite floats made JSON-safe (inf -> null)."""
    if isinstance(value, dict):
        return {k: to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def emit(result: dict[str, Any], as_json: bool, lines: list[str]) -> None:
    """Print ``result`` as JSON, or the human-readable ``lines``."""
    if as_json:
        print(json.dumps(to_jsonable(result), indent=1))
    else:
        print("\n".join(lines))


def progress(iterable=None, **kwargs):
    """A tqdm progress bar on stderr, quiet when stderr is not a terminal unless forced."""
    from tqdm import tqdm

    kwargs.setdefault("disable", None if sys.stderr.isatty() else True)
    kwargs.setdefault("leave", False)
    return tqdm(iterable, **kwargs)


def yaml_error_line(exc: Exception) -> str:
    """A YAML parser's error in one line: "line L, column C: <problem> (<context> at line l, column c)".

    PyYAML's own message spans several lines (each mark with the offending line and a caret under it)."""
    problem = getattr(exc, "problem", None)
    mark = getattr(exc, "problem_mark", None)
    if problem is None:  # a ReaderError (an unprintable character) or a bare YAMLError
        return " ".join(str(exc).split())
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    text = where + " ".join(str(problem).split())
    context, context_mark = getattr(exc, "context", None), getattr(exc, "context_mark", None)
    if context:
        at = f" at line {context_mark.line + 1}, column {context_mark.column + 1}" if context_mark is not None else ""
        text += f" ({' '.join(str(context).split())}{at})"
    return text


def read_config_file(path: str, sections: tuple[str, ...] = ()) -> dict[str, Any]:
    """A config mapping from a ``.yaml`` / ``.yml`` or ``.json`` file.

    Args:
        sections: the top-level sections the file may have (none: any field).

    Raises:
        TrajwpError: a missing or unparsable file, one that is not a mapping, or an unknown section.
    """
    from pathlib import Path

    from trajwp.errors import TrajwpError

    file = Path(path)
    try:
        text = file.read_text()
        if file.suffix.lower() in (".yaml", ".yml"):
            import yaml

            try:
                data = yaml.safe_load(text)
            except yaml.YAMLError as exc:
                raise TrajwpError(f"{file}: not a readable config file ({yaml_error_line(exc)})") from exc
        else:
            data = json.loads(text)
    except TrajwpError:
        raise
    except Exception as exc:
        raise TrajwpError(f"{file}: not a readable config file ({exc})") from exc
    if not isinstance(data, dict):
        raise TrajwpError(f"{file}: a config file must hold a mapping of fields, got {type(data).__name__}")
    unknown = sorted(set(data) - set(sections)) if sections else []
    if unknown:
        raise TrajwpError(f"{file}: unknown section(s) {unknown} (known: {', '.join(sections)})")
    for name in sections:
        if name in data and not isinstance(data[name], dict):
            raise TrajwpError(f"{file}: section {name!r} must be a mapping of fields, got {data[name]!r}")
    return data


def add_guidance_arguments(parser: argparse.ArgumentParser) -> None:
    """The TSDF guidance's settings at inference (``GuidanceConfig`` fields; default: the checkpoint's)."""
    parser.add_argument("--guidance-end", choices=("first", "last"), default=None, help="which end is guided")
    parser.add_argument("--guidance-steps", type=int_at_least(0), default=None, help="guided denoising steps")
    parser.add_argument("--guidance-step", type=float, default=None, help="gradient step of a guided denoising step")
    parser.add_argument(
        "--guidance-substeps", type=int_at_least(1), default=None, help="gradient steps a guided step is split into"
    )
    parser.add_argument(
        "--guidance-max-shift",
        type=float,
        default=None,
        help="cap on how far one guided denoising step moves a normalised coordinate",
    )


def guidance_overrides(args: argparse.Namespace) -> dict:
    """``{"guidance": {...}}`` of the flags :func:`add_guidance_arguments` added that were given."""
    fields = ("end", "steps", "step", "substeps", "max_shift")
    guidance = {f: getattr(args, f"guidance_{f}") for f in fields if getattr(args, f"guidance_{f}") is not None}
    return {"guidance": guidance} if guidance else {}
