# The rater trajectories of a rated WOD-E2E frame (validation: one frame per sequence).
# Placeholders with score -1 are not stored.
std_msgs/Header header
RatedTrajectory[] trajectories
