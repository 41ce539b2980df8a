# Ego state at one 10 Hz frame, with the 16-step (4 Hz) past that WOD-E2E carries.
std_msgs/Header header
string frame_name      # WOD-E2E frame name, "<sequence id>-<frame index>"; the submission key
uint32 frame_index
float32 speed          # m/s: norm of the last past velocity (the RFS initial speed)
float32 accel          # forward acceleration, m/s^2 as stored in the last past sample
float32 yaw_rate       # rad/s, left positive: heading change over the last two past steps
EgoTrajectory past     # t = -3.75 ... 0 s; the last sample is the origin
