"""silog: WOD-E2E logs, SI annotations, index, planner, replay and diffs."""

__version__ = "0.1.0"
