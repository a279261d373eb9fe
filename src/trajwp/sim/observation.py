"""The observation dict agents and environments receive (one definition for both).

:func:`observe` renders at once; :func:`observe_lazily` (what the evaluation harness hands agents)
renders the panorama only when ``rgb``, ``depth`` or ``semantic`` is first read, so an agent that is
still executing a plan action by action pays for no render it does not look at.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from trajwp.sim.protocol import Simulator


def observe(sim: Simulator, instruction: str) -> dict[str, Any]:
    """``rgb`` (12, N, N, 3) uint8, ``depth`` (12, N, N) float32 metres, ``instruction`` (text) and
    ``pose`` [x, y, z, heading] float32 (metres, radians) at the simulator's current pose."""
    panorama = sim.render()
    state = sim.get_state()
    return {
        "rgb": panorama.rgb,
        "depth": panorama.depth,
        "instruction": instruction,
        "pose": np.array([*state.position, state.heading], np.float32),
    }


class LazyObservation(dict):
    """An observation dict whose panorama keys are rendered on first access (``obs["rgb"]``)."""

    PANORAMA_KEYS = ("rgb", "depth", "semantic")

    def __init__(self, sim: Simulator, **fields: Any) -> None:
        super().__init__(**fields)
        self._sim = sim

    def __missing__(self, key: str) -> Any:
        if key not in self.PANORAMA_KEYS:
            raise KeyError(key)
        panorama = self._sim.render()
        self.update(rgb=panorama.rgb, depth=panorama.depth, semantic=panorama.semantic)
        return self[key]


def observe_lazily(sim: Simulator, instruction: str) -> LazyObservation:
    """As :func:`observe`, plus ``collided`` (whether the last action collided), rendering on demand."""
    state = sim.get_state()
    return LazyObservation(
        sim,
        instruction=instruction,
        pose=np.array([*state.position, state.heading], np.float32),
        collided=bool(sim.previous_step_collided),
    )
