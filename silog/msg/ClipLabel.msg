# One 2 Hz streaming clip of a sequence and its SI annotations (stages 1-3 of the SI pipeline).
std_msgs/Header header
string sequence_id
string frame_name              # the clip's anchor frame, "<sequence id>-<frame index>"
uint32 frame_index
uint32 clip_index              # 0, 1, 2 ... in time order within the sequence
int32 previous_clip_index      # -1 for the first clip
string previous_frame_name     # "" for the first clip
string route_command           # GO_STRAIGHT | GO_LEFT | GO_RIGHT | UNKNOWN
EgoTrajectory past             # 16 steps at 4 Hz, t = -3.75 ... 0 s
EgoTrajectory future           # 20 points at 4 Hz, t = 0.25 ... 5 s (empty in the test split)
bool has_kinematics            # false without a future: no meta-actions, intent unvalidated
string lon_action              # 7 longitudinal meta-actions, "" without kinematics
string lat_action              # 7 lateral meta-actions, "" without kinematics
KinematicFacts facts
string intent                  # one of the 20 taxonomy names, "" when none was given
int8 intent_index              # 0..19, -1 when none
string intent_source           # the annotator that produced it: rules | import | vlm
string rule_intent             # the rule pre-classification
string rule_reason
bool needs_llm                 # the kinematics fit several intents
bool validator_overrode        # the annotator's intent contradicted a meta-action axis
string proposed_intent         # what the annotator said (differs from intent when overridden)
string validator_reason
float32 confidence             # 0..1
string annotator               # annotator name
string annotator_version
string cot_perceive
string cot_predict
string cot_judge
string cot_plan
string cot_text                # "Perceive: ... Predict: ... Judge: ... Plan: ... <INTENT>name</INTENT>"
VqaPair[] vqa
string counterfactual_group    # "<family>-<8 hex>" when the clip belongs to a counterfactual pair, else ""
string counterfactual_variant  # which variant of the pair (e.g. red / green), "" when none
bool counterfactual_decision   # a decision clip: the pair's pasts are identical, futures differ
