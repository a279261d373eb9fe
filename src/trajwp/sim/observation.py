"""The observation dict agents and environments receive (one definition for both)."""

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
