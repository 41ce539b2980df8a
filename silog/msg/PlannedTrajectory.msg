# The SI planner's trajectory at one 2 Hz clip anchor (topic /plan/<run>/trajectory).
std_msgs/Header header         # stamp: the clip anchor time; frame_id: base_link at that time
string run                     # the plan run: the <run> of /plan/<run>/
string frame_name              # the anchor frame, "<sequence id>-<frame index>"
EgoTrajectory trajectory       # 20 points at 4 Hz, t = 0.25 ... 5 s; pos_x, pos_y only
string intent                  # the intent the action head was conditioned on (decoded or forced)
int8 intent_index              # 0..19, taxonomy order
string decoded_intent          # what the chain-of-thought decoded (the fallback when parsing failed)
int8 decoded_intent_index      # 0..19
bool forced_intent             # the run forced an intent instead of the decoded one
bool parse_ok                  # the CoT ended in a well-formed <INTENT>name</INTENT> span
float64 guidance_scale         # classifier-free guidance scale of the action head
bool distilled                 # the run used a distilled checkpoint
string checkpoint_hash         # the checkpoint the run used
float64 cot_latency_ms         # wall time of the chain-of-thought decode
float64 action_latency_ms      # wall time of the action head
string[] extra_names           # further per-clip numbers of the planner, by name
float64[] extra_values         # parallel to extra_names
