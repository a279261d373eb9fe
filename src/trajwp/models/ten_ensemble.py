"""Several trained TENs choosing together over the same navigator states.

The members read one state (the same features, candidates and instruction tokens: one acting config,
one vocabulary) and each gives its distribution over STOP and the ghosts. The ensemble's logits are the
mean of the members' log-probabilities, the log of their normalised geometric mean (a product of
experts): its argmax is the slot the members agree on most, and a slot any member rules out (-inf,
not a candidate) stays ruled out. Runs of one recipe differ by up to 8 points of SR between training
seeds (docs/experiments.md, "Stopping"); averaging their choices is the usual cure for that variance.
"""

from __future__ import annotations

import torch
from torch import nn

from trajwp.errors import TrajwpError
from trajwp.models.navigator_config import TENConfig

# What every member must agree on: the state's layout (widths, metric grid, trajectory length) and
# whether the trajectories reach the navigator at all (the twp-no-ten agent is the one without).
SHARED_FIELDS = (
    "node_feature_dim",
    "map_feature_dim",
    "metric_grid",
    "metric_cell",
    "max_trajectory_points",
    "trajectory_embedding",
    "trajectory_to_cell",
)


def shared_field_mismatch(first: TENConfig, other: TENConfig) -> str | None:
    """The first of :data:`SHARED_FIELDS` on which two members' configs differ ("name: a vs b"), or None."""
    for name in SHARED_FIELDS:
        if getattr(first, name) != getattr(other, name):
            return f"{name}: {getattr(first, name)} vs {getattr(other, name)}"
    return None


class TENEnsemble(nn.Module):
    """TEN members whose choices are averaged: ``forward(batch)`` (the batch of :class:`trajwp.models.ten.TEN`)
    gives ``logits`` (B, N), the members' mean log-softmax over the slots (-inf where a slot is no
    candidate), and ``member_log_probs`` (M, B, N), each member's own.

    Raises:
        TrajwpError: no members, or two that disagree on a field of :data:`SHARED_FIELDS` (named).
    """

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        if not members:
            raise TrajwpError("a navigator ensemble needs at least one member")
        for index, member in enumerate(members[1:], start=1):
            mismatch = shared_field_mismatch(members[0].config, member.config)
            if mismatch:
                raise TrajwpError(f"navigator ensemble member {index} does not read member 0's states ({mismatch})")
        self.members = nn.ModuleList(members)

    @property
    def config(self) -> TENConfig:
        """Member 0's config: the state layout every member shares (:data:`SHARED_FIELDS`)."""
        return self.members[0].config

    def forward(self, batch: dict) -> dict[str, torch.Tensor]:
        log_probs = torch.stack([torch.log_softmax(member(batch)["logits"], dim=-1) for member in self.members])
        return {"logits": log_probs.mean(dim=0), "member_log_probs": log_probs}
