"""Policies the loop composes: greedy with probability p(n), exploration otherwise."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim_collect.policies import Policy
from suction_data.episode.records import Frame, PickAction
from suction_data.geometry import PixelBox


class MixedPolicy:
    """The paper's greedy-policy sampling: pick ``n`` goes to ``greedy`` with probability
    ``p(n)`` and to ``explore`` otherwise; a greedy policy that sees nothing pickable hands the
    pick to exploration. ``n`` counts picks over the whole run, from ``start``: at each episode's
    start it is set from the picks the collection planned before it (``start_episode``)."""

    name = "mixed"

    def __init__(
        self, greedy: Policy | None, explore: Policy, p: Callable[[int], float], start: int = 0
    ) -> None:
        self.greedy, self.explore, self.p = greedy, explore, p
        self.start = self.n = start

    def start_episode(self, first_pick: int) -> None:
        """The collection's picks planned before this episode (``sim_collect.Policy``)."""
        self.n = self.start + first_pick

    def __call__(self, frame: Frame, roi: PixelBox, rng: np.random.Generator) -> PickAction | None:
        use_greedy = self.greedy is not None and rng.random() < self.p(self.n)
        self.n += 1
        if use_greedy:
            assert self.greedy is not None
            action = self.greedy(frame, roi, rng)
            if action is not None:
                return action
        return self.explore(frame, roi, rng)
