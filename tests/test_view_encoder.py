"""The navigator's view encoder: labels read from the semantic render agree with the scene, the held-out
measures by hand, the encoder's checkpoints and local pretrained backbones, `trajwp train encoder`
(its resume ends where an unbroken run ends), and the navigator's node features with the view features."""

from __future__ import annotations

import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import torch
import yaml

from conftest import BOX_ROOM, POSITION, build_scene
from navigator_states import random_states
from tiny_configs import TINY_RUN, TINY_TWP
from trajwp.cli.main import main
from trajwp.errors import TrajwpError
from trajwp.models.checkpoint import load_checkpoint, save_checkpoint
from trajwp.models.navigator_config import TENConfig, TextConfig
from trajwp.models.ten import KIND_CURRENT, TEN, sentence_concept_match
from trajwp.models.twp import TWP
from trajwp.models.view_encoder import ViewEncoder, ViewEncoderConfig
from trajwp.nav.nav_state import collate_states
from trajwp.nav.navigator import NavigatorActingConfig
from trajwp.sim.config import CameraConfig
from trajwp.sim.render import PanoramaRenderer
from trajwp.sim.scene import Room
from trajwp.sim.semantics import ROOM_TYPES, SurfaceStyle, Texture
from trajwp.sim.view_labels import (
    CONCEPT_INDEX,
    CONCEPTS,
    GROUP_SLICES,
    MIN_VIEW_SHARE,
    dominant_rooms,
    mentioned_concepts,
    near_view_labels,
    object_concepts,
    sentence_mentions,
    view_labels,
)
from trajwp.train.encoder_training import concept_measures
from trajwp.world.builder import SceneBuilder
from trajwp.world.furniture import box_mesh, quad_mesh

SOFA = (0.0, 0.0, -2.45, 1.0, 0.8, -2.05)  # against the -z wall, 0.55-0.95 m ahead of POSITION's view 0


@pytest.fixture(scope="module")
def sofa_room():
    """The box room (a bedroom) with a red velvet sofa against its -z wall."""
    x0, z0, x1, z1 = BOX_ROOM
    room = Room(0, "bedroom", BOX_ROOM)
    walls = build_scene([BOX_ROOM], [(x0, z0), (x1, z0), (x1, z1), (x0, z1)])
    builder = SceneBuilder()
    builder.add("floor", room, [quad_mesh(*BOX_ROOM, 0.0, up=True)])
    builder.add("ceiling", room, [quad_mesh(*BOX_ROOM, 3.0, up=False)])
    wall_faces = walls.faces[walls.face_category_id == walls.object_category_lut[3]]
    builder.add("wall", room, [(walls.vertices, wall_faces)])
    builder.add("sofa", room, [box_mesh(SOFA)], SurfaceStyle((200, 40, 40), "red", Texture.SPECKLE), "velvet")
    return builder.build([room], doors=[], metadata={})


def _labels_at(scene, heading: float = 0.0, resolution: int = 32):
    panorama = PanoramaRenderer(scene, CameraConfig(resolution=resolution, threads=1)).render(
        np.array(POSITION), heading
    )
    concepts = object_concepts(scene)
    return view_labels(panorama.semantic, concepts), dominant_rooms(panorama.semantic, concepts)


def test_a_view_facing_the_red_sofa_lists_sofa_red_and_velvet(sofa_room):
    labels, rooms = _labels_at(sofa_room)
    named = lambda view: {CONCEPTS[i] for i in np.flatnonzero(labels[view])}  # noqa: E731
    facing, behind = named(0), named(6)  # view 0 faces -z (the sofa), view 6 faces +z
    assert {"category:sofa", "colour:red", "material:velvet"} <= facing
    assert not {"category:sofa", "colour:red", "material:velvet"} & behind
    # the room's own (semantics.ROOM_STYLE): its type and lavender walls; its wooden floor where the floor is
    # seen (view 0's wall, 1 m ahead, hides it; view 6 looks 4 m across the room)
    assert {"room:bedroom", "wall:lavender", "category:wall"} <= facing
    assert {"room:bedroom", "wall:lavender", "floor:wooden", "category:floor"} <= behind
    assert "floor:wooden" not in facing
    assert (rooms == ROOM_TYPES.index("bedroom")).all()


def test_near_labels_list_the_sofa_beside_the_agent_and_nothing_across_the_room(sofa_room):
    """Horizontal distances: within 1.2 m view 0 sees the sofa (0.55-0.95 m ahead) and the wall behind it
    (1 m); view 6, 4 m from the far wall, 1.5 m or more from the side walls and seeing the floor from
    1.25 m out (the camera 1.25 m up, 45° down at the views' edge), sees nothing that near. Under 0.5 m
    nothing is near."""
    panorama = PanoramaRenderer(sofa_room, CameraConfig(resolution=32, threads=1)).render(np.array(POSITION), 0.0)
    concepts = object_concepts(sofa_room)
    near = near_view_labels(panorama.semantic, panorama.depth, concepts, 1.2, 90.0)
    seen = view_labels(panorama.semantic, concepts)
    assert (near <= seen).all()  # what is near is seen
    named = {CONCEPTS[i] for i in np.flatnonzero(near[0])}
    assert {"category:sofa", "colour:red", "material:velvet", "category:wall"} <= named
    assert near[6].sum() == 0 and seen[6].sum() > 0
    closer = near_view_labels(panorama.semantic, panorama.depth, concepts, 0.5, 90.0)
    assert closer.sum() == 0
    with pytest.raises(ValueError, match="not the same"):
        near_view_labels(panorama.semantic, panorama.depth[:, :4], concepts, 1.2, 90.0)
    with pytest.raises(ValueError, match="must be > 0"):
        near_view_labels(panorama.semantic, panorama.depth, concepts, 0.0, 90.0)


def test_near_concepts_are_a_privileged_block_matched_like_the_first():
    c = len(CONCEPTS)
    near = NavigatorActingConfig(view_features="labels", instruction_match=True, near_radius=1.5)
    assert (near.concept_blocks, near.semantic_width) == (2, 4 * c)
    assert NavigatorActingConfig(view_features="labels", near_radius=1.5).semantic_width == 2 * c
    assert NavigatorActingConfig(view_features="encoder", instruction_match=True).semantic_width == 2 * c
    for wrong in ({"view_features": "encoder", "near_radius": 1.5}, {"view_features": "labels", "near_radius": 0.0}):
        with pytest.raises(TrajwpError, match="near_radius"):
            NavigatorActingConfig(**wrong)


def test_an_object_under_the_view_share_is_not_seen(sofa_room):
    """An object covering less than MIN_VIEW_SHARE of a view's pixels is not listed; at the share it is."""
    concepts = object_concepts(sofa_room)
    sofa_id = next(o.id for o in sofa_room.objects.values() if o.category == "sofa")
    side = 100
    threshold = int(np.ceil(MIN_VIEW_SHARE * side * side))
    semantic = np.zeros((2, side, side), np.int32)
    semantic[0].flat[: threshold - 1] = sofa_id
    semantic[1].flat[:threshold] = sofa_id
    labels = view_labels(semantic, concepts)
    assert labels[:, CONCEPT_INDEX["category:sofa"]].tolist() == [0.0, 1.0]


def test_concepts_of_nothing_and_ids_outside_the_scene(sofa_room):
    concepts = object_concepts(sofa_room)
    assert not concepts[0].any()  # id 0: nothing hit
    assert view_labels(np.zeros((2, 4, 4), np.int32), concepts).sum() == 0
    assert (dominant_rooms(np.zeros((2, 4, 4), np.int32), concepts) == -1).all()
    with pytest.raises(ValueError, match="outside the scene's objects"):
        view_labels(np.full((1, 4, 4), len(concepts)), concepts)


def test_the_concepts_an_instruction_names_by_their_own_names():
    text = "Walk past the RED velvet sofa into the living room with the cream walls; stop by the tv stand."
    named = {CONCEPTS[i] for i in np.flatnonzero(mentioned_concepts(text))}
    assert named == {
        "category:sofa",
        "category:tv stand",
        "colour:red",
        "colour:cream",
        "wall:cream",  # the same word names both
        "material:velvet",
        "room:living room",
    }
    assert not mentioned_concepts("go to the sofas and the bedrooms").any()  # whole words only
    island = {CONCEPTS[i] for i in np.flatnonzero(mentioned_concepts("stop at the kitchen island"))}
    assert island == {"category:kitchen island"}  # not the kitchen: the word is the island's name
    both = {CONCEPTS[i] for i in np.flatnonzero(mentioned_concepts("pass the kitchen island into the kitchen"))}
    assert both == {"category:kitchen island", "room:kitchen"}
    with pytest.raises(TrajwpError, match="instruction_match"):
        NavigatorActingConfig(instruction_match=True)  # without view features


def test_each_sentence_names_its_own_concepts_the_last_sentence_first():
    text = "Walk past the red sofa. Then go into the kitchen! Stop by the bed."
    rows = sentence_mentions(text, 4)
    assert rows.shape == (4, len(CONCEPTS)) and not rows.flags.writeable
    named = [{CONCEPTS[i] for i in np.flatnonzero(row)} for row in rows]
    assert named == [{"category:bed"}, {"room:kitchen"}, {"category:sofa", "colour:red"}, set()]
    assert np.array_equal(sentence_mentions(text, 1)[0], rows[0])  # the last sentence, however many are read
    assert np.array_equal(rows.max(axis=0), mentioned_concepts(text))


def test_sentence_match_is_each_sentences_mean_and_largest_concept_probability():
    c = len(CONCEPTS)
    features = torch.zeros((1, 2, 3 + c))  # 3 F_env columns, then the concepts
    bed, sofa, red = (3 + CONCEPT_INDEX[name] for name in ("category:bed", "category:sofa", "colour:red"))
    features[0, 0, bed] = 0.9  # node 0 sees a bed
    features[0, 1, sofa], features[0, 1, red] = 0.8, 0.2  # node 1 a sofa, barely red
    features[0, :, :3] = 7.0  # F_env is never read
    match = sentence_concept_match(features, ["Pass the red sofa. Stop by the bed."], 3, offset=3)
    # columns: mean of sentences 0 (bed), 1 (red, sofa), 2 (none); then their largest
    expected = torch.tensor([[[0.9, 0.0, 0.0, 0.9, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0, 0.8, 0.0]]])
    torch.testing.assert_close(match, expected)


def test_sentence_match_of_two_blocks_matches_the_near_block_on_its_own():
    """The second block (what is within reach) is matched after the first: the bed seen far off by node
    0 gives no near match; node 1 stands beside it."""
    c = len(CONCEPTS)
    features = torch.zeros((1, 2, 3 + 2 * c))
    bed = 3 + CONCEPT_INDEX["category:bed"]
    features[0, :, bed] = 1.0  # both nodes see the bed
    features[0, 1, bed + c] = 0.5  # node 1 has it within reach in half its views
    match = sentence_concept_match(features, ["Stop by the bed."], 1, offset=3, blocks=2)
    # columns: seen mean, seen largest, near mean, near largest (the one sentence names the bed alone)
    torch.testing.assert_close(match, torch.tensor([[[1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 0.5, 0.5]]]))
    torch.testing.assert_close(sentence_concept_match(features, ["Stop by the bed."], 1, offset=3), match[..., :2])


def _sentence_matching_config() -> TENConfig:
    """A tiny navigator matching its last two sentences against 8 F_env columns and the concepts."""
    return TENConfig(
        text=TextConfig(vocab_size=50, layers=1),
        hidden=32,
        node_feature_dim=8 + len(CONCEPTS),
        map_feature_dim=6,
        layers=1,
        metric_grid=5,
        sentence_match=2,
        concept_offset=8,
    )


def test_a_sentence_matching_navigator_reads_which_sentence_names_what_a_node_sees():
    torch.manual_seed(0)
    config = _sentence_matching_config()
    ten = TEN(config).eval()
    states = random_states(2)
    for state, _, _ in states:
        state["node_features"] = np.concatenate(
            [state["node_features"], np.zeros((len(state["node_kind"]), len(CONCEPTS)), np.float16)], axis=1
        )
        state["node_features"][1, 8 + CONCEPT_INDEX["category:bed"]] = 1.0
    tokens = [k for _, _, k in states]
    batch = collate_states([s for s, _, _ in states], ["Pass the sofa. Stop by the bed."] * 2, tokens)
    swapped = collate_states([s for s, _, _ in states], ["Pass the bed. Stop by the sofa."] * 2, tokens)
    # the same words, the same tokens: only the sentence that names the bed differs
    assert not torch.allclose(ten(batch)["logits"], ten(swapped)["logits"], equal_nan=True)
    with pytest.raises(TrajwpError, match="concept_offset"):
        TEN(replace(config, concept_offset=9))  # the concepts would run past the node features


def test_a_stop_token_that_reads_the_current_node_is_the_stop_token_given_its_views():
    """With stop_reads_current, STOP's embedding is the one it would get with the current node's view
    features (and their match to the sentences) in its own slot; every other slot is untouched."""
    torch.manual_seed(0)
    config = _sentence_matching_config()
    plain = TEN(config).eval()
    reading = TEN(replace(config, stop_reads_current=True)).eval()
    reading.load_state_dict(plain.state_dict())  # no parameter of its own
    states = random_states(2)
    for state, _, _ in states:
        state["node_features"] = np.concatenate(
            [state["node_features"], np.zeros((len(state["node_kind"]), len(CONCEPTS)), np.float16)], axis=1
        )
        state["node_features"][:, 8 + CONCEPT_INDEX["category:bed"]] = np.linspace(0, 1, len(state["node_kind"]))
    texts, tokens = ["Pass the sofa. Stop by the bed."] * 2, [k for _, _, k in states]
    batch = collate_states([s for s, _, _ in states], texts, tokens)
    given = collate_states([s for s, _, _ in states], texts, tokens)
    current = (batch["node_kind"] == KIND_CURRENT).float().argmax(dim=1)
    given["node_features"][:, 0] = given["node_features"][torch.arange(2), current]
    with torch.no_grad():
        read = reading.node_embeddings(batch, None)
        torch.testing.assert_close(read, plain.node_embeddings(given, None))
        assert not torch.allclose(read[:, 0], plain.node_embeddings(batch, None)[:, 0])  # the flag does it
        torch.testing.assert_close(read[:, 1:], plain.node_embeddings(batch, None)[:, 1:])


def test_concept_measures_by_hand():
    labels = np.zeros((2, len(CONCEPTS)), np.uint8)
    probabilities = np.zeros((2, len(CONCEPTS)), np.float32)
    sofa, chair, red = CONCEPT_INDEX["category:sofa"], CONCEPT_INDEX["category:chair"], CONCEPT_INDEX["colour:red"]
    labels[0, [sofa, chair]] = 1  # view 0 holds a sofa and a chair: predicted sofa (hit) and nothing else
    labels[1, red] = 1  # view 1 holds red: predicted chair (a false positive), red missed
    probabilities[0, sofa] = 0.9
    probabilities[1, chair] = 0.7
    kitchen, office = ROOM_TYPES.index("kitchen"), ROOM_TYPES.index("office")
    probabilities[:, GROUP_SLICES["room"].start + kitchen] = 0.4  # the most probable room, below 0.5
    measures = concept_measures(probabilities, labels, np.array([kitchen, office]))
    assert measures["category_precision"] == pytest.approx(1 / 2)  # 1 hit of 2 predicted
    assert measures["category_recall"] == pytest.approx(1 / 2)  # 1 hit of 2 true
    assert measures["category_f1"] == pytest.approx(1 / 2)
    width = GROUP_SLICES["category"].stop - GROUP_SLICES["category"].start
    assert measures["category_accuracy"] == pytest.approx(1 - 2 / (2 * width))  # 2 wrong entries
    assert measures["colour_recall"] == 0.0 and measures["colour_f1"] == 0.0
    assert measures["room_top1"] == pytest.approx(1 / 2)


def test_view_encoder_checkpoints_round_trip_and_refuse_another_width(tmp_path):
    encoder = ViewEncoder(ViewEncoderConfig(image_size=16, width=8, embedding=16)).eval()
    save_checkpoint(tmp_path / "enc", "view_encoder", encoder)
    kind, loaded = load_checkpoint(tmp_path / "enc")
    rgb = torch.randint(0, 255, (3, 32, 32, 3), dtype=torch.uint8)
    depth = torch.rand(3, 32, 32) * 4
    assert kind == "view_encoder"
    assert torch.equal(loaded.eval()(rgb, depth), encoder(rgb, depth))
    assert encoder.concept_probabilities(rgb, depth).shape == (3, len(CONCEPTS))
    config = json.loads((tmp_path / "enc" / "config.json").read_text())
    config["config"]["embedding"] = 24
    (tmp_path / "enc" / "config.json").write_text(json.dumps(config))
    with pytest.raises(TrajwpError, match=r"tensor .backbone.head.bias. has shape \(16,\), the config gives \(24,\)"):
        load_checkpoint(tmp_path / "enc")
    with pytest.raises(TrajwpError, match="concepts"):
        ViewEncoderConfig(concepts=len(CONCEPTS) - 1)
    with pytest.raises(TrajwpError, match="weights"):
        ViewEncoderConfig(kind="clip")


def test_a_local_clip_folder_under_a_trained_head(tmp_path):
    from transformers import CLIPVisionConfig, CLIPVisionModel, ResNetConfig, ResNetModel

    vision = CLIPVisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=32, patch_size=16
    )
    CLIPVisionModel(vision).save_pretrained(tmp_path / "clip")
    encoder = ViewEncoder(ViewEncoderConfig(kind="clip", weights=str(tmp_path / "clip"), image_size=32, embedding=16))
    rgb = torch.randint(0, 255, (2, 40, 40, 3), dtype=torch.uint8)
    logits = encoder(rgb, torch.ones(2, 40, 40))
    assert logits.shape == (2, len(CONCEPTS))
    logits.sum().backward()
    assert encoder.classifier.weight.grad is not None
    assert all(p.grad is None for p in encoder.backbone.backbone.parameters())  # frozen
    save_checkpoint(tmp_path / "enc", "view_encoder", encoder)  # the backbone stays in its own folder
    _, loaded = load_checkpoint(tmp_path / "enc")
    assert torch.equal(loaded.eval()(rgb, torch.ones(2, 40, 40)), encoder.eval()(rgb, torch.ones(2, 40, 40)))
    ResNetModel(ResNetConfig(embedding_size=8, hidden_sizes=[8, 16], depths=[1, 1])).save_pretrained(tmp_path / "r")
    with pytest.raises(TrajwpError, match="is a 'resnet' model, expected 'clip'"):
        ViewEncoder(ViewEncoderConfig(kind="clip", weights=str(tmp_path / "r")))


TINY_ENCODER = {
    "model": {"image_size": 16, "width": 8, "embedding": 16},
    "train": {"panoramas_per_scene": 3, "val_panoramas_per_scene": 2, "epochs": 2, "resolution": 32, "workers": 1},
}


@pytest.mark.slow
def test_train_encoder_writes_a_run_and_resumes_to_the_same_weights(small_dataset, tmp_path, capsys, monkeypatch):
    data, _ = small_dataset
    config = tmp_path / "enc.yaml"
    config.write_text(yaml.safe_dump(TINY_ENCODER))
    args = ["train", "encoder", "--data", str(data), "--config", str(config)]
    assert main([*args, "--out", str(tmp_path / "whole")]) == 0
    whole = tmp_path / "whole"
    rows = list(csv.DictReader((whole / "log.csv").open()))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert {"train_loss", "val_loss", "val_category_f1", "val_room_top1"} <= set(rows[0])
    accuracy = json.loads((whole / "accuracy.json").read_text())
    assert accuracy["split"] == "val_unseen" and accuracy["views"] == 2 * 12  # one val_unseen scene
    assert all(0 <= accuracy[f"{g}_f1"] <= 1 for g in GROUP_SLICES)
    files = sorted((whole / "views" / "train").glob("*.npz"))
    assert len(files) == 2  # one per train scene
    with np.load(files[0]) as views:
        assert views["rgb"].shape == (3 * 12, 16, 16, 3) and views["labels"].shape == (36, len(CONCEPTS))
        assert views["labels"][:, CONCEPT_INDEX["category:floor"]].mean() > 0.5  # most views see the floor
    # killed in the second epoch, after its weights and log row, before its trainer state: the resume cuts
    # the log back, redoes the epoch and ends with the unbroken run's weights
    import trajwp.train.encoder_training as training

    real = training.save_torch_atomic

    def dies_saving_epoch_2(state, path, calls=[0]):  # noqa: B006 (a counter across calls)
        calls[0] += 1
        if calls[0] == 2:
            raise KeyboardInterrupt
        return real(state, path)

    monkeypatch.setattr(training, "save_torch_atomic", dies_saving_epoch_2)
    assert main([*args, "--out", str(tmp_path / "broken")]) != 0
    monkeypatch.setattr(training, "save_torch_atomic", real)
    broken = tmp_path / "broken"
    assert len(list(csv.DictReader((broken / "log.csv").open()))) == 2
    assert main([*args, "--out", str(broken)]) == 2  # a run is there: not overwritten
    assert "already holds a run" in capsys.readouterr().err
    assert main([*args, "--out", str(broken), "--resume"]) == 0
    assert (broken / "model.safetensors").read_bytes() == (whole / "model.safetensors").read_bytes()
    assert (broken / "log.csv").read_text() == (whole / "log.csv").read_text()
    assert main([*args, "--out", str(broken), "--resume", "--seed", "5"]) == 2  # another setting: refused
    assert "seed" in capsys.readouterr().err


def test_view_file_of_other_settings_is_refused(small_dataset, tmp_path):
    from dataclasses import replace

    from trajwp.data.view_samples import ViewSampleConfig, build_view_samples, view_file_name

    assert view_file_name("scenes/apt_0061/scene.glb") == "scenes__apt_0061__scene.glb.npz"
    assert view_file_name("/scans/x.ply") == "scans__x.ply.npz" != view_file_name("/scans/x.glb")
    with pytest.raises(TrajwpError, match="dividing the resolution 96"):
        ViewSampleConfig(resolution=96, image_size=64)
    data, _ = small_dataset
    cfg = ViewSampleConfig(panoramas_per_scene=1, resolution=16, image_size=16)
    build_view_samples(data, "val_unseen", tmp_path, cfg)
    with pytest.raises(TrajwpError, match="written with panoramas_per_scene 1, this run has 2"):
        build_view_samples(data, "val_unseen", tmp_path, replace(cfg, panoramas_per_scene=2))


def _tiny_navigator_run(data, folder, agent: dict, model: dict | None = None) -> list[str]:
    """The arguments of a one-episode `train ten` into ``folder / "r"`` on a tiny TWP saved there, with
    the acting settings ``agent`` and the model settings ``model``."""
    save_checkpoint(folder / "twp", "twp", TWP(TINY_TWP))
    config = folder / "tiny.yaml"
    sections = {"agent": TINY_RUN["agent"] | agent, "model": TINY_RUN["model"] | (model or {})}
    config.write_text(yaml.safe_dump(TINY_RUN | sections))
    args = ["train", "ten", "--data", str(data), "--twp", str(folder / "twp"), "--config", str(config)]
    args += ["--episodes", "1", "--epochs", "1", "--dagger-rounds", "0", "--val-episodes", "0"]
    return [*args, "--out", str(folder / "r")]


@pytest.mark.slow
@pytest.mark.parametrize("near_radius", [None, 2.0])
def test_navigator_node_features_carry_the_views_concepts(small_dataset, tmp_path, near_radius):
    """With view_features "labels" the node features are F_env then the views' concepts (with
    ``near_radius``, then what the views see within it, never more than they see): a visited node's
    concept columns are the mean of its 12 views' labels; the decision cache holds what the live
    rollout's policy saw (the same logits), its sentences matched against the concepts included."""
    from trajwp.nav.episode_runner import make_simulator, run_episode
    from trajwp.nav.nav_state import collate_states
    from trajwp.nav.navigator_checkpoint import load_bundle
    from trajwp.sim.episodes import read_split, resolve_scene
    from trajwp.train.decision_cache import _save_states, load_cache

    data, _ = small_dataset
    agent = {"view_features": "labels", "instruction_match": True, "near_radius": near_radius}
    blocks = 1 if near_radius is None else 2
    args = _tiny_navigator_run(data, tmp_path, agent, {"sentence_match": 3})
    assert main(args) == 0
    bundle = load_bundle(tmp_path / "r")
    assert bundle.ten.config.node_feature_dim == TINY_TWP.encoder.hidden + 2 * blocks * len(CONCEPTS)
    assert bundle.ten.config.concept_offset == TINY_TWP.encoder.hidden  # the concepts follow F_env
    assert bundle.ten.config.concept_blocks == blocks  # the sentences are matched against each block
    episode = read_split(data / "val_unseen" / "val_unseen.json.gz").episodes[0]
    sim = make_simulator(resolve_scene(episode.scene_id, data, episode.episode_id), resolution=32)
    live: list[torch.Tensor] = []
    policy = bundle.policy()

    def choose(state, instruction, tokens):
        with torch.no_grad():
            live.append(bundle.ten(collate_states([state], [instruction], [tokens]))["logits"][0])
        return policy(state, instruction, tokens)

    navigator = bundle.navigator(choose, record=True)
    run_episode(sim, navigator, episode, None)
    first = navigator.records[0]
    h, c = TINY_TWP.encoder.hidden, len(CONCEPTS)
    concepts = first["node_features"][1, h : h + c].astype(np.float32)  # slot 1: the first node
    assert concepts.max() <= 1 and concepts.sum() > 0
    assert concepts[CONCEPT_INDEX["category:floor"]] == pytest.approx(1.0, abs=1e-3)  # every view sees the floor
    if near_radius is not None:
        near = first["node_features"][1, h + c : h + 2 * c].astype(np.float32)
        assert 0 < near.sum() < concepts.sum() and (near <= concepts + 1e-6).all()
    named = first["node_features"][:, h + blocks * c :].astype(np.float32)  # the concepts the instruction names
    words = np.tile(mentioned_concepts(episode.instruction_text), blocks)
    expected = first["node_features"][:, h : h + blocks * c].astype(np.float32) * words
    assert np.array_equal(named, expected)
    _save_states(tmp_path / "0.pt", navigator.records, navigator.instruction, navigator.tokens)
    cached = load_cache([tmp_path])
    assert len(cached) == len(live)
    for (state, text, tokens), logits in zip(cached, live, strict=True):
        with torch.no_grad():
            again = bundle.ten(collate_states([state], [text], [tokens]))["logits"][0]
        assert torch.equal(again, logits)


@pytest.mark.slow
def test_train_ten_reads_the_view_encoder_and_refuses_another(small_dataset, tmp_path, capsys):
    """A navigator on the view encoder's features: its run names the encoder, an eval loads it; a resume
    with another encoder, a missing one or a checkpoint of another kind is refused in one line."""
    data, _ = small_dataset
    tiny = ViewEncoderConfig(image_size=16, width=8, embedding=16)
    save_checkpoint(tmp_path / "enc", "view_encoder", ViewEncoder(tiny))
    torch.manual_seed(1)
    save_checkpoint(tmp_path / "other", "view_encoder", ViewEncoder(tiny))
    assert main(_tiny_navigator_run(data, tmp_path, {}, {"sentence_match": 2})) == 2
    assert "sentence_match 2 matches sentences against view concepts" in capsys.readouterr().err
    args = _tiny_navigator_run(data, tmp_path, {})
    assert main([*args, "--view-features", "encoder"]) == 2
    assert "needs --view-encoder" in capsys.readouterr().err
    assert main([*args, "--view-encoder", str(tmp_path / "enc"), "--view-features", "labels"]) == 2
    assert "view_features 'encoder' only" in capsys.readouterr().err
    assert main([*args, "--view-encoder", str(tmp_path / "twp")]) == 2
    assert "is a 'twp' checkpoint, expected 'view_encoder'" in capsys.readouterr().err
    assert main([*args, "--view-encoder", "shipped:no_such_encoder"]) == 2
    assert "no shipped 'no_such_encoder' checkpoint" in capsys.readouterr().err
    assert main([*args, "--view-encoder", str(tmp_path / "enc")]) == 0
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    assert saved["view_encoder"] == str(tmp_path / "enc") and saved["agent"]["view_features"] == "encoder"
    assert saved["config"]["node_feature_dim"] == TINY_TWP.encoder.hidden + len(CONCEPTS)
    capsys.readouterr()
    assert main([*args, "--view-encoder", str(tmp_path / "other"), "--resume"]) == 2
    assert "view_encoder" in capsys.readouterr().err
    out = tmp_path / "eval"
    evaluation = ["eval", "nav", "--data", str(data), "--split", "val_unseen", "--agent", "twp", "--ckpt"]
    assert main([*evaluation, str(tmp_path / "r"), "--episodes", "1", "--resolution", "32", "--out", str(out)]) == 0
    assert json.loads((out / "summary.json").read_text())["metrics"]["episodes"] == 1
