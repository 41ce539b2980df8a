# A WOD-E2E EgoTrajectoryStates: parallel arrays sampled every time_step seconds, the first sample
# time_offset seconds after header.stamp. Positions are in the ego frame at header.stamp
# (base_link: +x forward, +y left, +z up, origin at the middle of the rear axle). Fields the source
# leaves unpopulated are empty arrays.
std_msgs/Header header
float32 time_step
float32 time_offset
float32[] pos_x
float32[] pos_y
float32[] pos_z
float32[] vel_x
float32[] vel_y
float32[] accel_x
float32[] accel_y
