"""Which scenario each sequence of a split plays.

The deck is a seeded permutation of every scenario once, followed by a seeded permutation of
the extra copies common scenarios get from their weight; sequence i plays card i mod len(deck).
So any split with at least as many sequences as scenarios shows every maneuver, while common
ones still come up about three times as often as the long tail.
"""

from __future__ import annotations

import numpy as np

from silog.synth.scenarios import SCENARIOS, ScenarioSpec


def scenario_deck(rng: np.random.Generator) -> list[ScenarioSpec]:
    unique = [SCENARIOS[i] for i in rng.permutation(len(SCENARIOS)).tolist()]
    extras = [spec for spec in SCENARIOS for _ in range(spec.weight - 1)]
    return unique + [extras[i] for i in rng.permutation(len(extras)).tolist()]
