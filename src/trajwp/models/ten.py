"""The Trajectory-Enhanced Navigator (TEN, §4.2): a dual-branch cross-modal transformer over the
trajectory-enhanced topo-metric map that scores STOP and every ghost node.

Topological branch (ETPNav): tokens [STOP, nodes...]; a node's embedding is its visual feature plus its
type and its position relative to the agent (with ``step_embedding``, also the decision it was made at
and how long ago that was), and a ghost's gets its trajectory edge feature e_τ
(:mod:`trajwp.models.trajectory_encoding`). Each layer: cross-attention to the instruction, then
graph-aware self-attention (GASA: a learned affine function of the pairwise graph distance / 30 added
to every head's attention logits), then an FFN.

Metric branch (BEVBert): tokens [STOP, G x G egocentric cells]; a cell's embedding is its projected
visual feature plus a learned cell-position embedding, enhanced with the e_τ of the trajectories
crossing it. Each layer: cross-attention, standard self-attention, FFN. A ghost's metric score is read
at its end point (bilinear on the cell grid); ghosts outside the grid have none.

Two FFN heads score each branch; the scores are blended by a learned sigmoid weight of the two STOP
tokens (BEVBert's fusion), and a softmax over STOP and the ghosts picks. Batch keys (B decisions, N
node slots with STOP at 0, P trajectory points, G² cells, L tokens; egocentric metres, x right,
y forward):

    texts (B,) str; tokens (B, L) int; node_features (B, N, H); node_kind (B, N) int (0 STOP,
    1 visited, 2 current, 3 ghost); node_mask (B, N) bool; node_position (B, N, 3) [x, y, graph
    distance from the current node]; node_step (B, N) int (the decision each node was made at:
    :func:`trajwp.nav.nav_state.node_steps`); graph_distance (B, N, N) m; traj_features (B, N, P, C);
    traj_points (B, N, P, 2); traj_mask (B, N, P) bool; bev_features (B, G², C); bev_mask (B, G²) bool;
    bev_crossing (B, G², N) points of each node's trajectory per cell; candidate_mask (B, N) bool;
    target (B,) int and goal_distance (B, N) geodesic metres to the goal (training:
    :meth:`trajwp.nav.teacher.Teacher.goal_distances`); with ``sentence_progress``, optionally
    progress_target (B, S) (training: the sentence each decision carries out, rows of zeros where
    unknown) and progress_focus (B, S) (replaces the predicted focus: teacher forcing).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from trajwp.errors import TrajwpError, require
from trajwp.models.instruction_encoder import MAX_SENTENCES, build_instruction_encoder, token_sentences
from trajwp.models.navigator_config import TENConfig
from trajwp.models.trajectory_encoding import TrajectoryEncoder, trajectory_to_cell
from trajwp.sim.view_labels import CONCEPTS, sentence_mentions

NODE_KINDS = 4  # STOP, visited, current, ghost
KIND_CURRENT = 2  # the node_kind of the agent's node (trajwp.nav.nav_state's)
GOAL_DISTANCE_SCALE = 5.0  # metres per unit of the goal-distance head's output
GOAL_DISTANCE_CAP = 10.0  # metres: farther targets are regressed as this far


class GraphAwareSelfAttention(nn.Module):
    """Multi-head self-attention with an additive bias a·(d / scale) + b from the pairwise graph
    distances d (ETPNav's GASA). Shapes: x (B, N, D), distance (B, N, N) m, mask (B, N) -> (B, N, D)."""

    def __init__(self, hidden: int, heads: int, scale: float, graph_aware: bool = True) -> None:
        super().__init__()
        self.heads, self.scale = heads, scale
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.out = nn.Linear(hidden, hidden)
        # Without graph distances (the metric branch) it is standard self-attention, with no affine map.
        self.distance_affine = nn.Linear(1, 1) if graph_aware else None

    def distance_bias(self, distance: torch.Tensor) -> torch.Tensor:
        """(B, N, N) the bias added to the logits: the learned affine map of distance / scale."""
        return self.distance_affine((distance / self.scale).unsqueeze(-1)).squeeze(-1)

    def forward(self, x: torch.Tensor, distance: torch.Tensor | None, mask: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        use_distance = distance is not None and self.distance_affine is not None
        bias = self.distance_bias(distance) if use_distance else torch.zeros((b, n, n), dtype=x.dtype)
        bias = bias.masked_fill(~mask[:, None, :], float("-inf"))[:, None]  # (B, 1, N, N) for every head
        attended = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        return self.out(attended.transpose(1, 2).reshape(b, n, d))


class CrossModalLayer(nn.Module):
    """Cross-attention to the text, then (graph-aware) self-attention, then an FFN; post-norm residuals."""

    def __init__(self, hidden: int, heads: int, scale: float, dropout: float, graph_aware: bool = True) -> None:
        super().__init__()
        # Dropout on the residual branches only: on attention probabilities it costs more than the
        # attention itself on a CPU (a random mask per logit).
        self.cross = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.self_attention = GraphAwareSelfAttention(hidden, heads, scale, graph_aware)
        self.ffn = nn.Sequential(nn.Linear(hidden, 2 * hidden), nn.GELU(), nn.Linear(2 * hidden, hidden))
        self.norms = nn.ModuleList([nn.LayerNorm(hidden) for _ in range(3)])
        self.drop = nn.Dropout(dropout)

    def forward(
        self,
        x: torch.Tensor,
        mask: torch.Tensor,
        text: torch.Tensor,
        text_mask: torch.Tensor,
        distance: torch.Tensor | None = None,
    ) -> torch.Tensor:
        attended, _ = self.cross(x, text, text, key_padding_mask=~text_mask, need_weights=False)
        x = self.norms[0](x + self.drop(attended))
        x = self.norms[1](x + self.drop(self.self_attention(x, distance, mask)))
        return self.norms[2](x + self.drop(self.ffn(x)))


class TextFromGraph(nn.Module):
    """The instruction's tokens (B, L, D) attend to the graph's nodes (B, N, D), then an FFN; post-norm
    residuals (LXMERT's language-side co-attention)."""

    def __init__(self, hidden: int, heads: int, dropout: float) -> None:
        super().__init__()
        self.cross = nn.MultiheadAttention(hidden, heads, batch_first=True)
        self.ffn = nn.Sequential(nn.Linear(hidden, 2 * hidden), nn.GELU(), nn.Linear(2 * hidden, hidden))
        self.norms = nn.ModuleList([nn.LayerNorm(hidden) for _ in range(2)])
        self.drop = nn.Dropout(dropout)

    def forward(self, text: torch.Tensor, nodes: torch.Tensor, node_mask: torch.Tensor) -> torch.Tensor:
        attended, _ = self.cross(text, nodes, nodes, key_padding_mask=~node_mask, need_weights=False)
        text = self.norms[0](text + self.drop(attended))
        return self.norms[1](text + self.drop(self.ffn(text)))


def sentence_concept_match(
    node_features: torch.Tensor, texts: list[str], sentences: int, offset: int, blocks: int = 1
) -> torch.Tensor:
    """(B, N, 2 x sentences x blocks): for each of the instructions' last ``sentences`` sentences (the
    last first, :func:`trajwp.sim.view_labels.sentence_mentions`), the mean and the largest of each
    node's concept probabilities (``node_features`` (B, N, H) columns ``offset`` onwards, len(CONCEPTS)
    of them) over the concepts the sentence names; zeros for a sentence that names none. With
    ``blocks`` = 2, the same of the next len(CONCEPTS) columns (the concepts within reach) after them."""
    named = torch.from_numpy(np.stack([sentence_mentions(text, sentences) for text in texts]))  # (B, S, C)
    counts = named.sum(dim=-1).clamp(min=1)[:, None, :]
    parts = []
    for block in range(blocks):
        start = offset + block * len(CONCEPTS)
        concepts = node_features[..., start : start + len(CONCEPTS)]
        parts.append(torch.einsum("bnc,bsc->bns", concepts, named) / counts)
        parts.append((concepts[:, :, None, :] * named[:, None]).amax(dim=-1))
    return torch.cat(parts, dim=-1)


def _score_head(hidden: int) -> nn.Module:
    return nn.Sequential(nn.Linear(hidden, hidden), nn.GELU(), nn.LayerNorm(hidden), nn.Linear(hidden, 1))


class TEN(nn.Module):
    """The navigator: ``forward(batch)`` gives the fused logits (B, N) over STOP (slot 0) and the
    ghosts (other slots -inf), and each branch's; with ``masked_words``, in training mode, the words'
    id logits (B, L, V) as ``masked_words``."""

    def __init__(self, config: TENConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or TENConfig()
        # A pretrained text model is loaded from its own folder: checkpoints leave it out.
        self.frozen_prefixes = ("text.backbone.",) if cfg.text.kind != "word" else ()
        d = cfg.hidden
        self.text = build_instruction_encoder(cfg.text, d, cfg.dropout)
        self.node_visual = nn.Linear(cfg.node_feature_dim, d)
        self.node_kind = nn.Embedding(NODE_KINDS, d)
        self.node_position = nn.Sequential(nn.Linear(4, d), nn.GELU(), nn.Linear(d, d))
        self.node_norm = nn.LayerNorm(d)
        if cfg.step_embedding:
            self.node_step = nn.Embedding(cfg.max_steps, d)  # the decision a node was made at
            self.node_age = nn.Embedding(cfg.max_steps, d)  # decisions since then (the current node: 0)
        if cfg.sentence_match:
            require(
                cfg.concept_offset + cfg.concept_blocks * len(CONCEPTS) <= cfg.node_feature_dim,
                "TENConfig",
                "concept_offset",
                cfg.concept_offset,
                f"+ {cfg.concept_blocks} x {len(CONCEPTS)} concepts within node_feature_dim {cfg.node_feature_dim} "
                "(sentence_match needs view features)",
            )
            self.node_sentence = nn.Linear(2 * cfg.sentence_match * cfg.concept_blocks, d)
        self.uses_trajectories = cfg.trajectory_embedding or (cfg.trajectory_to_cell and cfg.metric_branch)
        if self.uses_trajectories:  # no unused parameters (DistributedDataParallel needs every one used)
            self.trajectory = TrajectoryEncoder(cfg.map_feature_dim, d, cfg.max_trajectory_points, cfg.heads)
        self.topo_layers = nn.ModuleList(
            [CrossModalLayer(d, cfg.heads, cfg.graph_distance_scale, cfg.dropout) for _ in range(cfg.layers)]
        )
        if cfg.text_from_graph:  # none after the last layer: nothing would read it
            self.text_updates = nn.ModuleList([TextFromGraph(d, cfg.heads, cfg.dropout) for _ in range(cfg.layers - 1)])
        if cfg.sentence_progress:
            self.progress_query = nn.Linear(d, d)
            self.progress_key = nn.Linear(d, d)
            self.sentence_current = nn.Parameter(torch.zeros(d))
            self.sentence_done = nn.Parameter(torch.zeros(d))
            for p in (self.sentence_current, self.sentence_done):
                nn.init.normal_(p, std=0.02)
        self.topo_score = _score_head(d)
        if cfg.masked_words:
            self.word_prediction = nn.Sequential(
                nn.Linear(d, d), nn.GELU(), nn.LayerNorm(d), nn.Linear(d, cfg.text.vocab_size)
            )
        if cfg.goal_distance_head:
            self.goal_distance = _score_head(d)
        if cfg.metric_branch:
            cells = cfg.metric_grid**2
            self.cell_visual = nn.Linear(cfg.map_feature_dim, d)
            self.cell_position = nn.Parameter(torch.zeros(1, cells, d))
            self.cell_unobserved = nn.Parameter(torch.zeros(d))
            self.metric_stop = nn.Parameter(torch.zeros(1, 1, d))
            for p in (self.cell_position, self.metric_stop):
                nn.init.normal_(p, std=0.02)
            self.cell_norm = nn.LayerNorm(d)
            self.metric_layers = nn.ModuleList(
                [CrossModalLayer(d, cfg.heads, cfg.graph_distance_scale, cfg.dropout, False) for _ in range(cfg.layers)]
            )
            self.metric_score = _score_head(d)
            self.fuse = nn.Linear(2 * d, 1)

    # -- pieces ---------------------------------------------------------------------------------

    def trajectory_edges(self, batch: dict) -> torch.Tensor:
        """e_τ per node slot (B, N, D); zeros where a slot has no trajectory."""
        b, n, p, c = batch["traj_features"].shape
        flat_mask = batch["traj_mask"].reshape(b * n, p)
        edges = torch.zeros((b * n, self.config.hidden), dtype=batch["traj_features"].dtype)
        rows = flat_mask.any(dim=1).nonzero(as_tuple=True)[0]
        if len(rows):
            encoded = self.trajectory(
                batch["traj_features"].reshape(b * n, p, c)[rows],
                batch["traj_points"].reshape(b * n, p, 2)[rows],
                flat_mask[rows],
            )
            edges = edges.index_copy(0, rows, encoded)
        return edges.view(b, n, -1)

    def node_embeddings(self, batch: dict, edges: torch.Tensor | None) -> torch.Tensor:
        position = batch["node_position"]
        distance = torch.linalg.norm(position[..., :2], dim=-1, keepdim=True)
        geometry = torch.cat([position[..., :2] / 5.0, distance / 5.0, position[..., 2:3] / 10.0], dim=-1)
        views = self.node_visual(batch["node_features"])
        if self.config.sentence_match:
            cfg = self.config
            match = sentence_concept_match(
                batch["node_features"], batch["texts"], cfg.sentence_match, cfg.concept_offset, cfg.concept_blocks
            )
            views = views + self.node_sentence(match)
        if self.config.stop_reads_current:
            current = (batch["node_kind"] == KIND_CURRENT).to(views.dtype)[..., None]  # (B, N, 1): one per row
            views = torch.cat([(current * views).sum(dim=1, keepdim=True), views[:, 1:]], dim=1)
        x = views + self.node_kind(batch["node_kind"]) + self.node_position(geometry)
        if self.config.step_embedding:
            last = self.config.max_steps - 1
            step = batch["node_step"]
            now = step.max(dim=1, keepdim=True).values  # the current node's: every other was made before
            x = x + self.node_step(step.clamp(max=last)) + self.node_age((now - step).clamp(min=0, max=last))
        if edges is not None:
            x = x + edges  # v̂_node = v_node + e_τ
        return self.node_norm(x)

    def metric_logits(
        self, batch: dict, text: torch.Tensor, text_mask: torch.Tensor, edges: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Metric-branch logits (B, N) (meaningless where a ghost lies off the grid), the in-grid mask
        (B, N) (STOP always in), and the metric STOP token (B, D)."""
        cfg = self.config
        g = cfg.metric_grid
        observed = batch["bev_mask"]
        cells = torch.where(
            observed[..., None], self.cell_visual(batch["bev_features"]), self.cell_unobserved.expand(1, 1, -1)
        )
        cells = cells + self.cell_position
        if edges is not None and cfg.trajectory_to_cell:
            cells = trajectory_to_cell(cells, batch["bev_crossing"], edges)
        b = cells.shape[0]
        x = self.cell_norm(torch.cat([self.metric_stop.expand(b, 1, -1), cells], dim=1))
        mask = torch.ones(x.shape[:2], dtype=torch.bool)
        for layer in self.metric_layers:
            x = layer(x, mask, text, text_mask)
        grid = x[:, 1:].transpose(1, 2).reshape(b, -1, g, g)  # rows forward y, columns right x
        half = g * cfg.metric_cell / 2.0
        points = batch["node_position"][..., :2]
        inside = (points.abs() < half).all(dim=-1)
        sampled = F.grid_sample(grid, (points / half).unsqueeze(1), align_corners=False)[:, :, 0].transpose(1, 2)
        stop = self.metric_score(x[:, :1]).squeeze(-1)  # slot 0 scores the metric STOP token
        logits = torch.cat([stop, self.metric_score(sampled[:, 1:]).squeeze(-1)], dim=1)
        inside = torch.cat([torch.ones_like(inside[:, :1]), inside[:, 1:]], dim=1)
        return logits, inside, x[:, 0]

    def sentence_progress(
        self, x: torch.Tensor, batch: dict, text: torch.Tensor, text_mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The current node's prediction of the sentence being carried out: logits (B, S) over the
        instruction's sentences (S = MAX_SENTENCES, later ones pooled into the last; -inf where a
        sentence is absent), from the node tokens x (B, N, D) and the words (B, L, D); and each word's
        sentence (B, L)."""
        ids = batch["tokens"][:, : text.shape[1]]
        sentence = token_sentences(ids, text_mask, self.config.text.sentence_end_token).clamp(max=MAX_SENTENCES - 1)
        members = F.one_hot(sentence, MAX_SENTENCES).to(text.dtype) * text_mask[..., None]  # (B, L, S)
        counts = members.sum(dim=1)  # (B, S)
        pooled = torch.einsum("bls,bld->bsd", members, text) / counts.clamp(min=1)[..., None]
        current = ((batch["node_kind"] == KIND_CURRENT).to(x.dtype)[..., None] * x).sum(dim=1)  # (B, D)
        scale = x.shape[-1] ** -0.5
        logits = torch.einsum("bd,bsd->bs", self.progress_query(current), self.progress_key(pooled)) * scale
        return logits.masked_fill(counts == 0, float("-inf")), sentence

    def marked_words(self, words: torch.Tensor, sentence: torch.Tensor, focus: torch.Tensor) -> torch.Tensor:
        """The words (B, L, D) marked with a focus (B, S) over the sentences: + p(its sentence) x the
        "current" embedding + p(a later sentence) x the "done" one; ``sentence`` (B, L)."""
        current = focus.gather(1, sentence)
        later = (focus.flip(1).cumsum(1).flip(1) - focus).gather(1, sentence)  # p(focus > the word's sentence)
        return words + current[..., None] * self.sentence_current + later[..., None] * self.sentence_done

    # -- forward --------------------------------------------------------------------------------

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        cfg = self.config
        text, text_mask = self.text.encode(batch["texts"], batch["tokens"])
        edges = self.trajectory_edges(batch) if self.uses_trajectories else None
        x = self.node_embeddings(batch, edges if cfg.trajectory_embedding else None)
        mask = batch["node_mask"]
        words = text
        progress = None
        for i, layer in enumerate(self.topo_layers):
            x = layer(x, mask, words, text_mask, batch["graph_distance"])
            if cfg.text_from_graph and i < len(self.text_updates):
                words = self.text_updates[i](words, x, mask)
            if cfg.sentence_progress and i == 0:
                progress, sentence = self.sentence_progress(x, batch, text, text_mask)
                focus = batch.get("progress_focus")
                focus = torch.softmax(progress, dim=1) if focus is None else focus
                words = self.marked_words(words, sentence, focus)
        topo = self.topo_score(x).squeeze(-1)
        candidates = batch["candidate_mask"]
        out = {"topo": topo.masked_fill(~candidates, float("-inf"))}
        if progress is not None:
            out["progress"] = progress
        if cfg.masked_words and self.training:  # training's alone: the agent's choice never reads it
            out["masked_words"] = self.word_prediction(words)  # the words after they read the graph
        if cfg.goal_distance_head:
            out["goal_distance"] = GOAL_DISTANCE_SCALE * self.goal_distance(x).squeeze(-1)
        if cfg.metric_branch:
            metric, inside, metric_stop = self.metric_logits(batch, text, text_mask, edges)
            weight = torch.sigmoid(self.fuse(torch.cat([x[:, 0], metric_stop], dim=-1)))  # (B, 1)
            fused = torch.where(inside, weight * topo + (1 - weight) * metric, topo)
            out["metric"] = metric.masked_fill(~candidates | ~inside, float("-inf"))
            out["fuse_weight"] = weight.squeeze(-1)
        else:
            fused = topo
        out["logits"] = fused.masked_fill(~candidates, float("-inf"))
        return out

    def loss(self, batch: dict) -> dict[str, torch.Tensor]:
        """:func:`navigation_loss` of this batch's forward."""
        return navigation_loss(self.forward(batch), batch["target"], batch.get("goal_distance"))


def soft_teacher_targets(target: torch.Tensor, goal_distance: torch.Tensor, temperature: float) -> torch.Tensor:
    """(B, N) target distributions that share the teacher's choice among the ghosts about as close to
    the goal: where the teacher moves, softmax(-(d - d_min) / temperature) over the ghosts' geodesic
    distances ``goal_distance`` (B, N) metres (STOP, the visited nodes and padding get 0); where it
    stops, all mass on STOP. ``temperature`` metres, > 0; its limit 0 is the teacher's slot alone."""
    moving = target != 0  # slot 0 is STOP (the batch layout of the module docstring)
    ghosts = torch.isfinite(goal_distance)
    ghosts[:, 0] = False
    nearest = goal_distance.masked_fill(~ghosts, torch.inf).min(dim=1, keepdim=True).values
    scores = (-(goal_distance - nearest) / temperature).masked_fill(~ghosts, float("-inf"))
    soft = torch.softmax(scores.masked_fill(~moving[:, None], 0.0), dim=1)
    hard = F.one_hot(target, goal_distance.shape[1]).to(soft.dtype)
    return torch.where(moving[:, None], soft, hard)


def navigation_loss(
    out: dict[str, torch.Tensor],
    target: torch.Tensor,
    goal_distance: torch.Tensor | None = None,
    soft_targets: float = 0.0,
    distance_loss: float = 0.0,
    weight: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Cross-entropy of the fused logits (B, N) to the teacher: to its slots ``target`` (B,), or with
    ``soft_targets`` > 0 (metres) to :func:`soft_teacher_targets` of ``goal_distance`` (B, N); with
    ``weight`` (B,), the decisions' mean weighted by it (each decision's cross-entropy times its weight,
    over the weights' sum: :mod:`trajwp.train.branch_points`); with
    ``distance_loss`` > 0, plus that weight times :func:`goal_distance_error` of the model's
    ``out["goal_distance"]`` (its ``goal_distance_head``), reported as ``distance_error``. Also
    the accuracy (the teacher's slot chosen) and, with ``goal_distance``, the regret: the mean of how
    much farther (geodesic metres) from the goal the chosen slot is than the teacher's (0 where they
    agree; below 0 where STOP, the agent's own distance, is nearer than the teacher's slot), over the
    decisions whose chosen ghost the goal can be reached from (an unreachable one's distance is +inf)."""
    logits = out["logits"]
    if soft_targets > 0:
        if goal_distance is None:
            raise TrajwpError("soft_targets needs the decisions' goal_distance (a cache recorded with it)")
        weights = soft_teacher_targets(target, goal_distance, soft_targets)
        log_p = torch.log_softmax(logits, dim=1)
        each = -torch.where(weights > 0, weights * log_p, torch.zeros_like(log_p)).sum(dim=1)
    else:
        each = F.cross_entropy(logits, target, reduction="none")
    loss = each.mean() if weight is None else (weight * each).sum() / weight.sum()
    chosen = logits.argmax(dim=1)
    accuracy = (chosen == target).float().mean()
    losses = {"loss": loss, "accuracy": accuracy.detach()}
    if distance_loss > 0:
        if goal_distance is None or "goal_distance" not in out:
            raise TrajwpError(
                "distance_loss needs the decisions' goal_distance (a cache recorded with it) and a navigator "
                "with goal_distance_head"
            )
        error = goal_distance_error(out["goal_distance"], goal_distance)
        losses["loss"] = loss + distance_loss * error["loss"]
        losses["distance_error"] = error["mean_absolute"]
    if goal_distance is not None:
        regret = choice_regret(chosen, target, goal_distance)
        reachable = torch.isfinite(regret)
        losses["regret"] = regret[reachable].mean().detach() if reachable.any() else torch.tensor(0.0)
    return losses


def instruction_contrast_loss(
    logits: torch.Tensor, mismatched_logits: torch.Tensor, target: torch.Tensor, contrasted: torch.Tensor
) -> torch.Tensor:
    """How much the teacher's choice ``target`` (B,) fails to be likelier under each decision's own
    instruction (fused ``logits`` (B, N)) than under another episode's (``mismatched_logits`` (B, N), the
    same states): the mean of softplus(log p_other(target) - log p_own(target)) over the decisions where
    ``contrasted`` (B,) bool, log 2 where the words change nothing; zero (with a gradient path) where
    none is contrasted."""
    if not contrasted.any():
        return logits.masked_fill(~torch.isfinite(logits), 0.0).sum() * 0.0
    own = torch.log_softmax(logits, dim=1).gather(1, target[:, None]).squeeze(1)
    other = torch.log_softmax(mismatched_logits, dim=1).gather(1, target[:, None]).squeeze(1)
    return F.softplus(other - own)[contrasted].mean()


def goal_distance_error(predicted: torch.Tensor, goal_distance: torch.Tensor) -> dict[str, torch.Tensor]:
    """The goal-distance head's error over the slots the goal can be reached from (finite
    ``goal_distance`` (B, N) metres: STOP and the reachable ghosts; the visited nodes, the unreachable
    ghosts and the padding are +inf): ``loss``, the smooth L1 of ``predicted`` (B, N) metres against the
    targets capped at GOAL_DISTANCE_CAP, both in units of GOAL_DISTANCE_SCALE; ``mean_absolute``, metres
    (detached). Zeros where no slot is reachable."""
    reachable = torch.isfinite(goal_distance)
    if not reachable.any():
        zero = predicted.sum() * 0.0
        return {"loss": zero, "mean_absolute": zero.detach()}
    target = goal_distance[reachable].clamp(max=GOAL_DISTANCE_CAP)
    guess = predicted[reachable]
    loss = F.smooth_l1_loss(guess / GOAL_DISTANCE_SCALE, target / GOAL_DISTANCE_SCALE)
    return {"loss": loss, "mean_absolute": (guess - target).abs().mean().detach()}


def choice_regret(chosen: torch.Tensor, target: torch.Tensor, goal_distance: torch.Tensor) -> torch.Tensor:
    """(B,) metres: how much farther from the goal (geodesic) each chosen slot (B,) is than the
    teacher's ``target`` (B,), read from ``goal_distance`` (B, N); +inf where the chosen ghost is
    unreachable."""
    return (goal_distance.gather(1, chosen[:, None]) - goal_distance.gather(1, target[:, None])).squeeze(1)


def masked_word_loss(logits: torch.Tensor, target: torch.Tensor) -> dict[str, torch.Tensor]:
    """The masked words' cross-entropy: the word-id ``logits`` (B, L', V) of ``out["masked_words"]``
    against the hidden words' ids ``target`` (B, L) (-1 where a word was not hidden; columns past the
    encoder's L' are dropped); ``loss`` and ``accuracy`` (the hidden words predicted exactly;
    detached). Zeros, with a gradient path, where no word was hidden."""
    target = target[:, : logits.shape[1]]
    hidden = target >= 0
    if not hidden.any():
        zero = logits.sum() * 0.0
        return {"loss": zero, "accuracy": zero.detach()}
    chosen = logits[hidden]
    loss = F.cross_entropy(chosen, target[hidden])
    return {"loss": loss, "accuracy": (chosen.argmax(dim=1) == target[hidden]).float().mean().detach()}


def progress_loss(progress: torch.Tensor, progress_target: torch.Tensor) -> dict[str, torch.Tensor]:
    """The sentence-progress head's soft cross-entropy: ``progress`` logits (B, S) (-inf where a sentence
    is absent) against ``progress_target`` (B, S) distributions, over the decisions whose target is
    known (a row of zeros: unknown); ``loss`` and ``accuracy`` (the predicted sentence carries target
    mass; detached). Zeros, with a gradient path, where no target is known.

    Raises:
        TrajwpError: a target on a sentence absent from the logits (an alignment that does not match
            the tokens)."""
    absent = (progress_target > 0) & ~torch.isfinite(progress)
    if absent.any():
        row, sentence = (int(v) for v in absent.nonzero()[0])
        raise TrajwpError(
            f"progress target of decision {row} of the batch on sentence {sentence}, which its instruction's tokens "
            "do not have (the alignment and the sentence-end token disagree)"
        )
    known = progress_target.sum(dim=1) > 0
    if not known.any():
        zero = progress.masked_fill(~torch.isfinite(progress), 0.0).sum() * 0.0
        return {"loss": zero, "accuracy": zero.detach()}
    log_p = torch.log_softmax(progress[known], dim=1)
    weights = progress_target[known]
    loss = -torch.where(weights > 0, weights * log_p, torch.zeros_like(log_p)).sum(dim=1).mean()
    hit = weights.gather(1, progress[known].argmax(dim=1, keepdim=True)).squeeze(1) > 0
    return {"loss": loss, "accuracy": hit.float().mean().detach()}
