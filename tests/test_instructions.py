"""Generated instructions say what the path does."""

import itertools
import math

import numpy as np

from trajwp.data.instructions.generator import InstructionGenerator, _turn_word
from trajwp.data.instructions.phrases import _STOP_AT, _STOP_BARE, _STOP_IN, ROOM_WORDS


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


FOLLOWING = ("then", "next", "finally", "afterwards", "again", "eventually", "soon after", "continuing on")
FOLLOWING += ("moving on", "after a moment", "at that point", "once inside", "as a next step")


def _check_reads_in_order(text: str) -> None:
    """No word twice in a row; nothing that follows on opens the first sentence; "first" opens only the
    first sentence and "finally" only the last before the stop."""
    from trajwp.sim.episodes import tokenize

    words = [w for w in tokenize(text) if w.isalpha()]
    assert all(a != b for a, b in itertools.pairwise(words)), text
    sentences = [s.strip().lower() for s in text.split(". ") if s.strip()]
    assert not any(sentences[0].startswith(w + " ") or sentences[0].startswith(w + ",") for w in FOLLOWING), text
    assert not any(s.startswith("first") for s in sentences[1:]), text
    assert not any(s.startswith("finally") for s in sentences[:-2]), text


def test_a_whole_split_reads_in_order(small_dataset):
    from trajwp.sim.episodes import read_split

    data, _ = small_dataset
    texts = [
        e.instruction_text
        for s in ("train", "val_seen", "val_unseen")
        for e in read_split(data / s / f"{s}.json.gz").episodes
    ]
    assert len(texts) >= 20
    for text in texts:
        _check_reads_in_order(text)


def test_many_instructions_read_in_order(apartments):
    """Hundreds of instructions over paths through every room of three apartments, many draws each."""
    for scene in list(apartments.values())[:3]:
        writer = InstructionGenerator(scene)
        rooms = [np.array([r.center[0], 0.0, r.center[1]]) for r in scene.rooms]
        rng = np.random.default_rng(0)
        for draw in range(100):
            order = rng.permutation(len(rooms))[: 2 + draw % max(1, len(rooms) - 1)]
            _check_reads_in_order(writer.describe(np.array([rooms[i] for i in order]), float(rng.uniform(-3, 3)), rng))


def test_a_colour_that_holds_its_shade_is_not_shaded_again(apartments):
    from dataclasses import replace

    writer = InstructionGenerator(apartments[0])
    mark = replace(writer.landmarks[0], colour="dark brown", shade="dark")
    phrases = {writer._phrase(mark, np.random.default_rng(seed))[0] for seed in range(200)}
    assert any("dark brown" in p for p in phrases)
    assert not any(w in p for p in phrases for w in ("dark dark", "deep dark"))
