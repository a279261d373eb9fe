"""``trajwp train twp``: train the TWP (or, with ``--model cwp``, the node-centric baseline);
``trajwp train ten``: train the navigator on a frozen TWP; ``trajwp train encoder``: the navigator's
view encoder, on labelled views of the train scenes."""

from __future__ import annotations

import argparse

from trajwp.cli.common import add_output_arguments, emit, int_at_least, progress, read_config_file, seed_value


def register(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train the predictors and the navigator")
    commands = train.add_subparsers(dest="train_command", metavar="COMMAND", required=True)
    twp = commands.add_parser(
        "twp",
        help="train the Trajectory Waypoint Predictor (or the CWP baseline) on shards of 'trajwp collect'",
        description=(
            "AdamW with a cosine schedule; validation on --val-shards after every epoch; OUT/model.safetensors + "
            "OUT/config.json + OUT/trainer.pt after every epoch and every 500 steps (train: {checkpoint_every: N}), "
            "OUT/log.csv; --resume continues a killed run from its last checkpoint. --config takes a YAML "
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
    twp.add_argument("--epochs", type=int_at_least(1), default=None)
    twp.add_argument("--batch-size", type=int_at_least(1), default=None)
    twp.add_argument("--seed", type=seed_value, default=None)
    twp.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out with its settings (another setting is refused; more --epochs extend it)",
    )
    add_output_arguments(twp)
    twp.set_defaults(func=cmd_train)
    register_ten(commands)
    register_encoder(commands)
    register_ensemble(commands)


def _staged_progress(command: str):
    """A progress bar and its ``(stage, step, total, losses)`` callback, which restarts the bar per stage."""
    bar = progress(total=None, desc=command, unit="step")

    def advance(stage: str, step: int, total: int, losses: dict[str, float]) -> None:
        if bar.total != total or bar.n > step:
            bar.reset(total=total)
        bar.set_description(f"{command} {stage}")
        bar.update(step - bar.n)
        bar.set_postfix({k: f"{v:.3f}" for k, v in losses.items()})

    return bar, advance


def cmd_train(args: argparse.Namespace) -> int:
    from trajwp.config_fields import config_from_json, config_in_file
    from trajwp.models.factory import config_class
    from trajwp.train.predictor_training import TrainConfig, train_predictor

    sections = read_config_file(args.config, ("model", "train")) if args.config else {}
    model_fields = dict(sections.get("model", {}))
    encoder = dict(model_fields.get("encoder") or {})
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
    with config_in_file(args.config):
        model_config = config_from_json(config_class(args.model), model_fields, "model")
        train_config = config_from_json(TrainConfig, train_fields, "train")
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


def register_ten(commands: argparse._SubParsersAction) -> None:
    ten = commands.add_parser(
        "ten",
        help="train the Trajectory-Enhanced Navigator on a frozen TWP: expert stage, then DAgger",
        description=(
            "Stage 1 caches the teacher's decisions on the train episodes (OUT/cache/expert) and trains on them; "
            "stage 2 runs DAgger rounds. OUT/model.safetensors + OUT/config.json + OUT/trainer.pt after every epoch, "
            "OUT/log.csv; --resume continues a killed run. --config takes YAML or JSON with 'model:' (TENConfig "
            "fields), 'train:' (NavigatorTrainConfig) and 'agent:' (NavigatorActingConfig). Several processes: "
            "torchrun --nproc_per_node 2 -m trajwp.cli.main train ten ..."
        ),
    )
    ten.add_argument("--data", required=True, help="dataset folder (train and val_unseen splits)")
    ten.add_argument(
        "--twp", required=True, help="TWP run folder, or shipped / shipped:NAME (frozen: features and candidates)"
    )
    ten.add_argument(
        "--cwp", default=None, help="CWP run folder (or shipped:NAME): train the node-centric 'cwp' agent's navigator"
    )
    ten.add_argument("--out", required=True, help="run folder")
    ten.add_argument("--config", default=None, help="YAML or JSON with 'model:', 'train:' and 'agent:' sections")
    ten.add_argument("--text", choices=("word", "minilm", "bert"), default=None, help="instruction encoder")
    ten.add_argument("--text-weights", default=None, help="local folder of a BERT-family model (--text bert)")
    ten.add_argument("--no-trajectory", action="store_true", help="without the trajectory embedding (twp-no-ten)")
    ten.add_argument(
        "--view-features",
        choices=("none", "encoder", "labels"),
        default=None,
        help="what each view holds, beside F_env in the node features: the view encoder's concepts (encoder), "
        "or the scene's own labels (labels: privileged, the diagnosis's upper bound)",
    )
    ten.add_argument(
        "--view-encoder",
        default=None,
        help="run folder of 'trajwp train encoder', or shipped:encoder (--view-features encoder)",
    )
    ten.add_argument(
        "--episodes", type=int_at_least(1), default=None, help="train episodes the teacher walks (default all)"
    )
    ten.add_argument("--epochs", type=int_at_least(1), default=None, help="stage-1 epochs")
    ten.add_argument("--dagger-rounds", type=int_at_least(0), default=None)
    ten.add_argument("--dagger-episodes", type=int_at_least(1), default=None)
    ten.add_argument(
        "--val-episodes", type=int_at_least(0), default=None, help="val_unseen episodes navigated per epoch"
    )
    ten.add_argument(
        "--workers", type=int_at_least(1), default=None, help="processes running the decision cache's episodes"
    )
    ten.add_argument(
        "--cache-from",
        action="append",
        default=[],
        metavar="DIR",
        help="another run's expert cache (RUN/cache/expert; repeatable): its episodes that this run would record "
        "the same (a merged dataset's first dataset: same ids, instructions and tokens) are linked, not run again",
    )
    ten.add_argument("--device", choices=("cpu", "cuda"), default=None)
    ten.add_argument("--seed", type=seed_value, default=None)
    ten.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out with its settings (another setting is refused; more --dagger-rounds, "
        "or more --epochs before DAgger began, extend it; --workers and --device may change)",
    )
    add_output_arguments(ten)
    ten.set_defaults(func=cmd_train_ten)


def cmd_train_ten(args: argparse.Namespace) -> int:
    from trajwp.config_fields import config_from_json, config_in_file
    from trajwp.models.navigator_config import TENConfig
    from trajwp.models.shipped import resolve_checkpoint
    from trajwp.nav.navigator import NavigatorActingConfig
    from trajwp.train.navigator_train_config import NavigatorTrainConfig
    from trajwp.train.navigator_training import train_navigator
    from trajwp.train.run_files import environment_count

    for name, default, least in (("WORLD_SIZE", 1, 1), ("RANK", 0, 0)):
        environment_count(name, default, least)  # torchrun's: refused before any work where they do not parse
    sections = read_config_file(args.config, ("model", "train", "agent")) if args.config else {}
    model_fields = dict(sections.get("model", {}))
    text = dict(model_fields.get("text") or {})
    if args.text:
        text["kind"] = args.text
    if args.text_weights:
        text["weights"] = args.text_weights
    if text:
        model_fields["text"] = text
    if args.no_trajectory:
        model_fields |= {"trajectory_embedding": False, "trajectory_to_cell": False}
    train_fields = dict(sections.get("train", {}))
    for key in ("episodes", "epochs", "dagger_rounds", "dagger_episodes", "val_episodes", "workers", "device", "seed"):
        if getattr(args, key) is not None:
            train_fields[key] = getattr(args, key)
    agent_fields = dict(sections.get("agent", {}))
    if args.cwp:
        agent_fields |= {"candidates": "cwp", "guidance": False}
    if args.view_features:
        agent_fields["view_features"] = args.view_features
    elif args.view_encoder:
        agent_fields.setdefault("view_features", "encoder")
    bar, advance = _staged_progress("train ten")

    with config_in_file(args.config):
        configs = (
            config_from_json(TENConfig, model_fields, "model"),
            config_from_json(NavigatorTrainConfig, train_fields, "train"),
            config_from_json(NavigatorActingConfig, agent_fields, "agent"),
        )
    row = train_navigator(
        args.data,
        args.out,
        resolve_checkpoint(args.twp),
        *configs,
        resolve_checkpoint(args.cwp),
        args.resume,
        advance,
        resolve_checkpoint(args.view_encoder),
        tuple(args.cache_from),
    )
    bar.close()
    if environment_count("RANK", 0) == 0:  # under torchrun, one process reports
        emit(row, args.json, [f"wrote {args.out}: " + ", ".join(f"{k} {v}" for k, v in row.items())])
    return 0


def register_encoder(commands: argparse._SubParsersAction) -> None:
    encoder = commands.add_parser(
        "encoder",
        help="train the navigator's view encoder on labelled views of the train scenes",
        description=(
            "Renders panoramas where the train episodes' agents stand (OUT/views/train, and held out "
            "OUT/views/val_unseen), labels every view from its semantic render (the categories, colours and "
            "materials of what it sees, the room type, wall colour and floor) and trains the encoder to predict "
            "them. OUT/model.safetensors + OUT/config.json + OUT/trainer.pt + a row of OUT/log.csv every epoch; "
            "OUT/accuracy.json: the held-out precision, recall and F1 per label group. --resume continues a "
            "killed run. --kind dinov3 / clip with --weights DIR puts a frozen local model under a trained head."
        ),
    )
    encoder.add_argument("--data", required=True, help="dataset folder (train and val_unseen splits)")
    encoder.add_argument("--out", required=True, help="run folder")
    encoder.add_argument("--config", default=None, help="YAML or JSON with 'model:' and 'train:' sections")
    encoder.add_argument("--kind", choices=("cnn", "dinov3", "clip", "resnet50"), default=None, help="backbone")
    encoder.add_argument("--weights", default=None, help="local folder of the dinov3 / clip / resnet50 model")
    encoder.add_argument("--epochs", type=int_at_least(1), default=None)
    encoder.add_argument("--panoramas-per-scene", type=int_at_least(1), default=None)
    encoder.add_argument("--workers", type=int_at_least(1), default=None, help="processes rendering the views")
    encoder.add_argument("--seed", type=seed_value, default=None)
    encoder.add_argument("--resume", action="store_true", help="continue the run in --out with its settings")
    add_output_arguments(encoder)
    encoder.set_defaults(func=cmd_train_encoder)


def cmd_train_encoder(args: argparse.Namespace) -> int:
    from trajwp.config_fields import config_from_json, config_in_file
    from trajwp.models.view_encoder import ViewEncoderConfig
    from trajwp.train.encoder_training import EncoderTrainConfig, train_view_encoder

    sections = read_config_file(args.config, ("model", "train")) if args.config else {}
    model_fields = dict(sections.get("model", {}))
    for key, value in (("kind", args.kind), ("weights", args.weights)):
        if value is not None:
            model_fields[key] = value
    if model_fields.get("kind", "cnn") != "cnn":
        model_fields.setdefault("image_size", 224)
    train_fields = dict(sections.get("train", {}))
    for key in ("epochs", "panoramas_per_scene", "workers", "seed"):
        if getattr(args, key) is not None:
            train_fields[key] = getattr(args, key)
    with config_in_file(args.config):
        model_cfg = config_from_json(ViewEncoderConfig, model_fields, "model")
        train_cfg = config_from_json(EncoderTrainConfig, train_fields, "train")
    bar, advance = _staged_progress("train encoder")

    row = train_view_encoder(args.data, args.out, model_cfg, train_cfg, args.resume, advance)
    bar.close()
    emit(row, args.json, [f"wrote {args.out}: " + ", ".join(f"{k} {v}" for k, v in row.items())])
    return 0


def register_ensemble(commands: argparse._SubParsersAction) -> None:
    ensemble = commands.add_parser(
        "ensemble",
        help="join trained navigators into one that averages their choices",
        description=(
            "Writes OUT, a navigator run that --ckpt, 'benchmark nav --agent AGENT=OUT' and 'ship --navigator' "
            "take like any other: at every decision each member scores STOP and the ghosts and the ensemble "
            "takes the slot of the largest mean log-probability. The members (two or more 'trajwp train ten' "
            "runs or their stages/NAME, the first being member 0) must share their TWP, CWP and view encoder "
            "weights, acting settings and vocabulary: a seed sweep of one recipe, or variants on one cache."
        ),
    )
    ensemble.add_argument(
        "--navigator", action="append", required=True, metavar="RUN", help="a trained navigator (repeat)"
    )
    ensemble.add_argument("--out", required=True, help="the new ensemble's folder (missing or empty)")
    add_output_arguments(ensemble)
    ensemble.set_defaults(func=cmd_train_ensemble)


def cmd_train_ensemble(args: argparse.Namespace) -> int:
    from trajwp.nav.navigator_ensemble_writer import write_navigator_ensemble

    out = write_navigator_ensemble(args.navigator, args.out)
    row = {"out": str(out), "members": len(args.navigator)}
    emit(row, args.json, [f"wrote {out}: an ensemble of {len(args.navigator)} navigators"])
    return 0
