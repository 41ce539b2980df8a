"""Planner evaluation: displacement errors, kinematic baselines, intent-faithfulness and the
diversity of intent sweeps. Plain numpy; trajectories are (..., 20, 2) in the ego frame."""
