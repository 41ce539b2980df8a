"""The log format: the ground floor every other part of silog builds on.

Topics, message types and builders, frame names and the routing command, clip anchors, the
intent taxonomy, trajectory states, the log writer and the one per-frame writer of the ego
channels that every dataset adapter uses. Nothing here imports any other part of silog (only
the package's ``__version__``), so converters, annotation, the index, the planner and the
replay all share this vocabulary without importing each other.
"""
