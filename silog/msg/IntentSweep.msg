# The planner's trajectory under every intent at one clip anchor (topic /plan/<run>/intent_sweep).
std_msgs/Header header         # stamp: the clip anchor time; frame_id: base_link
string run
string frame_name              # the anchor frame, "<sequence id>-<frame index>"
string intent                  # the intent of the run's own trajectory at this clip
int8 intent_index
string[] intents               # the 20 taxonomy names, in index order
EgoTrajectory[] trajectories   # one per entry of intents: 20 points at 4 Hz, pos_x, pos_y only
