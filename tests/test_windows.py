"""Clip windows in seconds keep the messages on their boundaries at epoch-scale log times."""

import random

from silog.windows import Window


def test_boundaries_on_a_message_keep_it_at_epoch_scale() -> None:
    rng = random.Random(3)
    for _ in range(10_000):
        t_ns = rng.randrange(1_600_000_000, 1_800_000_000) * 10**9 + rng.randrange(10**6) * 1000
        seconds = t_ns / 1e9  # what a query writes: float seconds, ~0.24 us resolution here
        starting = Window("log.mcap", seconds, seconds + 1.0)
        ending = Window("log.mcap", seconds - 1.0, seconds)
        assert starting.start_ns <= t_ns <= starting.end_ns
        assert ending.start_ns <= t_ns <= ending.end_ns
        # ... and reach no further than a microsecond past the boundary.
        assert t_ns - starting.start_ns < 1000 and ending.end_ns - t_ns < 1000


def test_a_window_from_zero_does_not_start_before_zero() -> None:
    assert Window("log.mcap", 0.0, 1.0).start_ns == 0
