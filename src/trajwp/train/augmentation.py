"""What keeps the navigator from fitting its training episodes instead of learning to follow them.

Measured on 600 cached train episodes (docs/experiments.md, "Where the navigator's gap is"): the navigator fits
94 % of its training decisions and 52 % of those of held-out episodes, and a navigator that reads no
words and no views does as well on the held-out ones (51 %). It fits each episode by what its views
look like and how its instruction is worded, and reads neither. Two remedies of the field, each a
training setting (:class:`trajwp.train.navigator_train_config.NavigatorTrainConfig`):

- ``paraphrases``: every epoch, each cached decision is read under one of its episode's instructions,
  its own or one of the generator's paraphrases (:mod:`trajwp.data.instruction_paraphrases`), drawn
  at random. This is Fried et al.'s speaker augmentation.
- ``instruction_contrast``: every training decision is also read under another episode's instruction
  (:func:`mismatched_instructions`), and the navigator is trained to find its teacher's choice more
  likely under its own instruction than under that one (:func:`trajwp.models.ten.instruction_contrast_loss`):
  a choice that the views alone decide earns nothing there, so the words must carry it.
- ``feature_dropout``: EnvDrop's environmental dropout (Tan et al. 2019). For every decision, a random
  share of the visual feature channels is zeroed: the same channels at every node, and at every
  trajectory point and metric cell. Survivors are scaled by 1 / (1 - p), so that an episode's look
  cannot be learned by heart.
- ``masked_word_loss``: DUET's and ETPNav's masked language modelling. In every training decision some
  of the instruction's words are hidden (:func:`mask_words`) and the navigator's words, after they
  have read the graph, predict them (``model.masked_words``): the colour of the landmark passed is
  in the views, not in the sentence around it. With ``masked_word_kind: concepts`` only the words
  that name what views hold are hidden, each with all its mentions (:func:`concept_words`).
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch

from trajwp.nav.navigator import NavigatorActingConfig, rematched_node_features
from trajwp.sim.episodes import InstructionVocab
from trajwp.sim.view_labels import CONCEPTS, mentioned_concepts

CachedDecision = tuple[dict[str, Any], str, np.ndarray]  # (state, instruction, tokens)


def paraphrased_pool(
    pool: list[CachedDecision],
    paraphrases: dict[int, list[str]],
    vocab: InstructionVocab,
    acting: NavigatorActingConfig,
    rng: random.Random,
    encoded: dict[str, tuple[np.ndarray, np.ndarray | None]] | None = None,
) -> list[CachedDecision]:
    """``pool`` with each decision under one of its episode's instructions drawn by ``rng``.

    The draw is among the decision's own instruction and its episode's paraphrases, which are looked up
    by the state's ``episode_id``. A decision's node features are recomputed for the drawn
    instruction where they read it (:func:`trajwp.nav.navigator.rematched_node_features`).
    Decisions of episodes without paraphrases keep their own instruction. Returns new tuples; the
    states of ``pool`` are not changed. ``encoded`` keeps each paraphrase's tokens and named concepts
    (text -> (tokens, mentioned or None)) from one call to the next: pass the same dict every epoch.
    """
    encoded = {} if encoded is None else encoded
    out: list[CachedDecision] = []
    for state, text, own_tokens in pool:
        choices = paraphrases.get(int(state.get("episode_id", -1)), [])
        pick = rng.randrange(len(choices) + 1)
        if pick == 0:
            out.append((state, text, own_tokens))
            continue
        new_text = choices[pick - 1]
        if new_text not in encoded:
            mentioned = mentioned_concepts(new_text) if acting.instruction_match else None
            encoded[new_text] = (np.asarray(vocab.encode(new_text), np.int64), mentioned)
        tokens, mentioned = encoded[new_text]
        features = rematched_node_features(state["node_features"], mentioned, acting)
        out.append((state | {"node_features": features}, new_text, tokens))
    return out


def mismatched_instructions(
    items: list[CachedDecision],
    acting: NavigatorActingConfig,
    mentioned: dict[str, np.ndarray] | None = None,
) -> tuple[list[CachedDecision], np.ndarray]:
    """Each decision of ``items`` under the next decision's instruction (the last under the first's):
    within a shuffled batch, another episode's, mostly of another scene. The node features are recomputed
    for it where they read the instruction (:func:`trajwp.nav.navigator.rematched_node_features`).
    Returns the new decisions and a (len(items),) bool mask, False where the instruction drawn is the
    decision's own episode's (nothing to contrast). ``mentioned`` keeps each text's named concepts
    (text -> (len(CONCEPTS),)) from one call to the next."""
    mentioned = {} if mentioned is None else mentioned
    out: list[CachedDecision] = []
    differs = np.zeros(len(items), dtype=bool)
    for i, (state, _, _) in enumerate(items):
        other_state, text, tokens = items[(i + 1) % len(items)]
        episode = state.get("episode_id")  # a state without one is taken to differ from every other
        differs[i] = episode is None or other_state.get("episode_id") != episode
        features = state["node_features"]
        if acting.instruction_match:
            if text not in mentioned:
                mentioned[text] = mentioned_concepts(text)
            features = rematched_node_features(features, mentioned[text], acting)
        out.append((state | {"node_features": features}, text, tokens))
    return out, differs


UNKNOWN_WORD = 1  # the navigator vocabulary's UNK id (PAD is 0): what a hidden word reads as


def concept_words(word_list: list[str]) -> torch.Tensor:
    """(len(word_list),) bool: the vocabulary's words that are a whole word of a concept's name
    (:data:`trajwp.sim.view_labels.CONCEPTS`: "sofa", "red", "island" of "kitchen island"): what the
    views can tell, and ``masked_word_kind: concepts`` hides."""
    names = {word for concept in CONCEPTS for word in concept.split(":", 1)[1].split()}
    return torch.tensor([word in names for word in word_list], dtype=torch.bool)


def mask_words(
    tokens: torch.Tensor,
    rate: float,
    generator: torch.Generator,
    keep: tuple[int, ...] = (),
    whole_words: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Hide words of ``tokens`` (B, L) int64 ids: (the ids with the hidden words read as UNK, the hidden
    words' ids (B, L) with -1 elsewhere). PAD, UNK and the ids of ``keep`` (the sentence end) are never
    hidden; ``rate`` 0 hides nothing.

    Without ``whole_words`` each word is hidden with probability ``rate`` (BERT's and DUET's). With it,
    a (V,) bool table over the vocabulary (:func:`concept_words`), only its words are hidden, a word
    and every other mention of it in the row together with probability ``rate``: no mention is left
    to tell it from the text, so only the views can."""
    hideable = (tokens > UNKNOWN_WORD) & ~torch.isin(tokens, torch.tensor(keep, dtype=tokens.dtype))
    if whole_words is None:
        hidden = hideable & (torch.rand(tokens.shape, generator=generator) < rate)
    else:
        drawn = torch.rand((tokens.shape[0], len(whole_words)), generator=generator) < rate  # (B, V)
        hidden = hideable & whole_words[tokens] & drawn.gather(1, tokens)
    return tokens.masked_fill(hidden, UNKNOWN_WORD), torch.where(hidden, tokens, torch.full_like(tokens, -1))


def drop_feature_channels(batch: dict[str, Any], p: float, generator: torch.Generator) -> dict[str, Any]:
    """A collated batch with environmental dropout at rate ``p``.

    Per decision, each channel of ``node_features`` (B, N, H) is zeroed with probability ``p`` at every
    node. One mask over the C map channels zeroes the same channels of ``traj_features`` (B, N, P, C)
    and ``bev_features`` (B, G², C), since both come from the panorama encoder's map. The channels kept
    are scaled by 1 / (1 - p). The batch's other keys are kept; ``p`` = 0 returns ``batch`` itself.
    """
    if p <= 0:
        return batch
    nodes = batch["node_features"]
    b, h, c = nodes.shape[0], nodes.shape[2], batch["traj_features"].shape[3]
    keep_nodes = (torch.rand((b, 1, h), generator=generator) >= p).to(nodes.dtype) / (1 - p)
    keep_map = (torch.rand((b, c), generator=generator) >= p).to(nodes.dtype) / (1 - p)
    return batch | {
        "node_features": nodes * keep_nodes,
        "traj_features": batch["traj_features"] * keep_map[:, None, None, :],
        "bev_features": batch["bev_features"] * keep_map[:, None, :],
    }
