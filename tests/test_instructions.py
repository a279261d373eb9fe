"""Generated instructions say what the path does."""

import math

import numpy as np

from trajwp.data.instructions import _STOP_AT, _STOP_BARE, _STOP_IN, ROOM_WORDS, InstructionGenerator, _turn_word


def test_turn_words_follow_the_heading_convention():
    assert _turn_word(math.radians(90)) == "left"  # + = a left turn (Habitat yaw)
    assert _turn_word(math.radians(-70)) == "right"
    assert _turn_word(math.radians(10)) is None
    assert _turn_word(math.radians(170)) == "around"


def test_instruction_names_rooms_turns_and_the_stop(apartments):
    scene = apartments[1]
    writer = InstructionGenerator(scene)
    # A path from the centre of one room to the centre of another, starting facing away from it.
    a, b = scene.rooms[0], scene.rooms[-1]
    nodes = np.array([[a.center[0], 0.0, a.center[1]], [b.center[0], 0.0, b.center[1]]])
    towards = math.atan2(-(nodes[1, 0] - nodes[0, 0]), -(nodes[1, 2] - nodes[0, 2]))
    text = writer.describe(nodes, towards + math.pi, np.random.default_rng(0))
    lower = text.lower()
    assert any(word in lower for word in ("around", "back", "opposite direction", "u-turn", "reverse"))
    assert any(name in lower for name in ROOM_WORDS[a.type])
    last = text.rsplit(". ", 1)[-1].lower()
    stops = [t.split("{")[0] for t in (*_STOP_AT, *_STOP_IN, *_STOP_BARE)]
    assert any(last.startswith(prefix) for prefix in stops), last


def test_landmark_side_is_geometric(apartments):
    writer = InstructionGenerator(apartments[0])
    # Walking towards -z (facing the Habitat default), -x is on the left.
    a, b = np.array([0.0, 0.0]), np.array([0.0, -2.0])
    assert writer._side(a, b, np.array([-1.0, -1.0])) == "left"
    assert writer._side(a, b, np.array([1.0, -1.0])) == "right"


def test_instructions_of_a_path_vary(apartments):
    scene = apartments[2]
    writer = InstructionGenerator(scene)
    nodes = np.array([[r.center[0], 0.0, r.center[1]] for r in scene.rooms[:3]])
    rng = np.random.default_rng(1)
    texts = {writer.describe(nodes, 0.0, rng) for _ in range(3)}
    assert len(texts) >= 2
