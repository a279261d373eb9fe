"""The figures of a TWP data collection (``stats.json``): counts and sums per scene, merged over shards."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from trajwp.data.clearance_refinement import SegmentOutcome


@dataclass
class SceneStats:
    """Counts and sums for ``stats.json`` (summed over scenes, then turned into means)."""

    graph_sources: int = 0
    demonstration_sources: int = 0
    trajectories: int = 0
    graph_trajectories: int = 0
    demonstration_trajectories: int = 0
    segments: int = 0
    outcomes: dict[str, int] = field(default_factory=lambda: {o.name.lower(): 0 for o in SegmentOutcome})
    sum_min_clearance_raw: float = 0.0
    sum_min_clearance_adjusted: float = 0.0
    sum_length_ratio: float = 0.0
    max_length_ratio: float = 0.0
    adjusted_points: int = 0
    adjusted_points_off_navigable: int = 0

    def add_segment(self, outcome: SegmentOutcome) -> None:
        self.outcomes[outcome.name.lower()] += 1

    def merge(self, other: SceneStats) -> None:
        for name, value in asdict(other).items():
            if name == "outcomes":
                for key, count in value.items():
                    self.outcomes[key] = self.outcomes.get(key, 0) + count
            elif name == "max_length_ratio":
                self.max_length_ratio = max(self.max_length_ratio, value)
            else:
                setattr(self, name, getattr(self, name) + value)

    def summary(self) -> dict[str, Any]:
        """The figures of ``stats.json``: means over the refined (non-collided) segments."""
        kept = max(1, self.segments)
        return {
            "samples": self.graph_sources + self.demonstration_sources,
            "graph_sources": self.graph_sources,
            "demonstration_sources": self.demonstration_sources,
            "trajectories": self.trajectories,
            "pairs": {"graph": self.graph_trajectories, "demonstration": self.demonstration_trajectories},
            "segments": self.segments,
            "rollouts": dict(self.outcomes),
            "rollouts_rejected": {"collision": self.outcomes.get("collision", 0)},
            "kept_raw": {k: self.outcomes.get(k, 0) for k in ("short", "out_of_bounds", "off_navigable")},
            "mean_min_clearance_raw": self.sum_min_clearance_raw / kept,
            "mean_min_clearance_adjusted": self.sum_min_clearance_adjusted / kept,
            "mean_length_ratio": self.sum_length_ratio / kept,
            "max_length_ratio": self.max_length_ratio,
            "adjusted_points_off_navigable": self.adjusted_points_off_navigable,
            "adjusted_points": self.adjusted_points,
        }
