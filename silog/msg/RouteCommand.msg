# WOD-E2E EgoIntent: the high-level routing command at this frame.
uint8 UNKNOWN=0
uint8 GO_STRAIGHT=1
uint8 GO_LEFT=2
uint8 GO_RIGHT=3
std_msgs/Header header
uint8 command
string name
