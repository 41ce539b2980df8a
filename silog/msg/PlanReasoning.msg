# The planner's chain-of-thought at one 2 Hz clip anchor (topic /plan/<run>/reasoning).
std_msgs/Header header         # stamp: the clip anchor time; frame_id: base_link
string run
string frame_name              # the anchor frame, "<sequence id>-<frame index>"
string cot_text                # as decoded: "Perceive: ... Plan: ... <INTENT>name</INTENT>"
string decoded_intent          # the intent the text names (the fallback when parsing failed)
int8 decoded_intent_index      # 0..19
bool parse_ok                  # the text ended in a well-formed <INTENT>name</INTENT> span
bool reasonless                # no reasoning besides the intent span (empty or headings only)
