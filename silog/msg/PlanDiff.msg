# Two plan runs compared at one 2 Hz clip (topic /diff/clip, written by silog diff --out).
# Distances and errors are in metres; a metric the clip cannot have (no logged future, not a
# rated frame) is NaN, so plots show a gap instead of a false zero.
std_msgs/Header header         # stamp: the clip anchor time; frame_id: base_link at that time
string frame_name              # the anchor frame, "<sequence id>-<frame index>"
string run_a                   # the run the deltas are taken from
string run_b                   # the run compared against it
float64 mean_distance          # mean over the 20 waypoints of |b_k - a_k|
float64 endpoint_distance      # |b_20 - a_20|, at t = 5 s
float64 ade3_a                 # ADE over 0.25 ... 3 s against the logged future
float64 ade3_b
float64 ade5_a                 # ADE over 0.25 ... 5 s against the logged future
float64 ade5_b
float64 fde5_a                 # error at t = 5 s against the logged future
float64 fde5_b
float64 rfs_a                  # rater feedback score on rated frames (0 ... 10)
float64 rfs_b
string intent_a                # the intent each run's action head was conditioned on
string intent_b
bool intents_agree
