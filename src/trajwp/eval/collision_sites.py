"""Where a navigator's collisions happen, from its ``episodes.jsonl`` rows.

Every trajectory action of a row lists the points that collided (``collided``), and every decision of a
navigator how many of its executed points walk back along old edges before the chosen trajectory
(``walk_back``). When a row's trajectory actions are its decisions' (one per decision: the TWP agents),
each collision is counted as on the walk back, on the fresh trajectory's last point, or on the rest of
the fresh trajectory; a row whose actions do not pair with its decisions (the rotate-then-forward
``cwp`` agent's walks back) counts its trajectory collisions as ``unpaired``. The
collisions of discrete moves (MOVE_FORWARD) are the rest of the row's ``collisions``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

SITES = ("walk_back", "trajectory", "last_point", "unpaired", "discrete")


def collision_sites(rows: Iterable[dict[str, Any]]) -> dict[str, int]:
    """Collisions by site (:data:`SITES`), summed over the rows."""
    sites = dict.fromkeys(SITES, 0)
    for row in rows:
        actions = [a for a in row.get("actions", []) if isinstance(a, dict)]
        decisions = [d for d in row.get("decisions", []) if "trajectory" in d]
        paired = len(actions) == len(decisions) and all(
            len(a["trajectory"]) == len(d["trajectory"]) and "walk_back" in d
            for a, d in zip(actions, decisions, strict=True)
        )
        on_trajectories = 0
        for index, action in enumerate(actions):
            collided = action.get("collided", [])
            on_trajectories += len(collided)
            if not paired:
                sites["unpaired"] += len(collided)
                continue
            back, last = decisions[index]["walk_back"], len(action["trajectory"]) - 1
            for point in collided:
                site = "walk_back" if point < back else "last_point" if point == last else "trajectory"
                sites[site] += 1
        sites["discrete"] += max(0, int(row.get("collisions", 0)) - on_trajectories)
    return sites
