"""Which scenario each sequence of a split plays.

The deck is a seeded permutation of every scenario once, followed by a seeded permutation of
the extra copies common scenarios get from their weight; the i-th ordinary sequence plays card
i mod len(deck). So any split with at least as many ordinary sequences as scenarios shows every
maneuver, while common ones still come up about three times as often as the long tail.

Counterfactual groups (:mod:`silog.synth.scenarios.counterfactual`) take a share of the
sequences: a group is two consecutive sequences, the variant with the cue then the one
without. Groups are spread evenly (error diffusion: a group starts wherever it keeps the
grouped sequences at or under the share), so every prefix of a split keeps the share; the
families come in seeded permutations, so every five groups show all five. A group never lacks
its second half: a last slot too short for one plays an ordinary scenario.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from silog.synth.scenarios import SCENARIOS, ScenarioSpec
from silog.synth.scenarios.counterfactual import FAMILIES, FamilySpec

DEFAULT_COUNTERFACTUAL_SHARE = 0.4


def scenario_deck(rng: np.random.Generator) -> list[ScenarioSpec]:
    unique = [SCENARIOS[i] for i in rng.permutation(len(SCENARIOS)).tolist()]
    extras = [spec for spec in SCENARIOS for _ in range(spec.weight - 1)]
    return unique + [extras[i] for i in rng.permutation(len(extras)).tolist()]


@dataclass(frozen=True)
class Card:
    """What one sequence plays: an ordinary scenario, or one variant of a counterfactual group."""

    spec: ScenarioSpec | None = None
    family: FamilySpec | None = None
    cue: bool = False  # the variant with the cue (the group's first sequence)
    group: int = -1  # the group's number within the split

    @property
    def cluster(self) -> str:
        source = self.family if self.family is not None else self.spec
        assert source is not None
        return source.cluster


def split_cards(
    sequences: int,
    share: float,
    deck: list[ScenarioSpec],
    family_rng: np.random.Generator,
) -> list[Card]:
    """The cards of a split's sequences in generation order. ``share`` 0 gives the ordinary
    deck alone, exactly as it always was."""
    cards: list[Card] = []
    order: list[FamilySpec] = []
    grouped = ordinary = groups = 0
    while len(cards) < sequences:
        start = len(cards)
        if start + 2 <= sequences and grouped + 2 <= share * (start + 2) + 1e-9:
            if groups == len(order):
                order += [FAMILIES[i] for i in family_rng.permutation(len(FAMILIES)).tolist()]
            family = order[groups]
            cards.append(Card(family=family, cue=True, group=groups))
            cards.append(Card(family=family, cue=False, group=groups))
            grouped += 2
            groups += 1
        else:
            cards.append(Card(spec=deck[ordinary % len(deck)]))
            ordinary += 1
    return cards
