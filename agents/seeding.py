"""Held-out scene seeds: the reset seeds of evaluation episodes, kept apart from training's."""

from __future__ import annotations

import numpy as np


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """Per-episode reset seeds drawn from ``seed``.

    Training seeds its envs with small integers (``seed + rank``); evaluation seeds come
    from a SeedSequence spawned with a distinct key, so held-out scenes never repeat them.

    Args:
        seed: The evaluation's seed.
        episodes: How many episode seeds to draw.

    Returns:
        ``episodes`` seeds, each a uint32 as an int.
    """
    ss = np.random.SeedSequence([seed, 0x5EA1])
    return [int(s) for s in ss.generate_state(episodes, dtype=np.uint32)]
