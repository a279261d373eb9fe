"""``trajwp train twp``: train the TWP (or, with ``--model cwp``, the node-centric baseline)."""

from __future__ import annotations

import argparse

from trajwp.cli.common import add_output_arguments, emit, progress, read_config_file


def register(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train the predictors")
    commands = train.add_subparsers(dest="train_command", metavar="COMMAND", required=True)
    twp = commands.add_parser(
        "twp",
        help="train the Trajectory Waypoint Predictor (or the CWP baseline) on shards of 'trajwp collect'",
        description=(
            "AdamW with a cosine schedule; validation on --val-shards after every epoch; OUT/model.safetensors + "
            "OUT/config.json after every epoch, OUT/log.csv; --resume continues a killed run. --config takes a YAML "
            "or JSON file with 'model:' (TWPConfig / CWPConfig fields) and 'train:' (TrainConfig fields)."
        ),
    )
    twp.add_argument("--shards", required=True, help="training shards")
    twp.add_argument("--val-shards", default=None, help="validation shards (val_unseen)")
    twp.add_argument("--out", required=True, help="run folder")
    twp.add_argument("--model", choices=("twp", "cwp"), default="twp", help="twp (default) or the cwp baseline")
    twp.add_argument("--config", default=None, help="YAML or JSON with 'model:' and 'train:' sections")
    twp.add_argument("--rgb", choices=("cnn", "dinov3", "resnet50", "none"), default=None, help="RGB encoder")
    twp.add_argument("--rgb-weights", default=None, help="local folder of the dinov3 / resnet50 model")
    twp.add_argument("--depth", choices=("cnn", "ddppo"), default=None, help="depth encoder")
    twp.add_argument("--depth-weights", default=None, help="gibson-2plus-resnet50.pth for ddppo")
    twp.add_argument("--epochs", type=int, default=None)
    twp.add_argument("--batch-size", type=int, default=None)
    twp.add_argument("--seed", type=int, default=None)
    twp.add_argument("--resume", action="store_true", help="continue the run in --out")
    add_output_arguments(twp)
    twp.set_defaults(func=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from trajwp.models.checkpoint import config_class
    from trajwp.models.config import config_from_json
    from trajwp.train.predictor_training import TrainConfig, train_predictor

    sections = read_config_file(args.config) if args.config else {}
    model_fields = dict(sections.get("model", {}))
    encoder = dict(model_fields.get("encoder", {}))
    for key, value in (
        ("rgb", args.rgb),
        ("rgb_weights", args.rgb_weights),
        ("depth", args.depth),
        ("depth_weights", args.depth_weights),
    ):
        if value is not None:
            encoder[key] = value
    if args.model == "cwp" and "rgb" not in encoder:
        encoder["rgb"] = "none"
    if encoder:
        model_fields["encoder"] = encoder
    train_fields = dict(sections.get("train", {}))
    for key, value in (("epochs", args.epochs), ("batch_size", args.batch_size), ("seed", args.seed)):
        if value is not None:
            train_fields[key] = value
    model_config = config_from_json(config_class(args.model), model_fields)
    train_config = config_from_json(TrainConfig, train_fields)
    bar = progress(total=None, desc=f"train {args.model}", unit="step")

    def advance(step: int, total: int, losses: dict[str, float]) -> None:
        bar.total = total
        bar.update(step - bar.n)
        bar.set_postfix({k: f"{v:.3f}" for k, v in losses.items()})

    row = train_predictor(
        args.model, args.shards, args.out, model_config, train_config, args.val_shards, args.resume, advance
    )
    bar.close()
    emit(row, args.json, [f"wrote {args.out}: " + ", ".join(f"{k} {v:.4g}" for k, v in row.items())])
    return 0
