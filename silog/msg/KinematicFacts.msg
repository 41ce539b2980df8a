# What the meta-action labeler measured over the future 3 s window (see docs/SCHEMA.md).
float32 start_speed            # m/s
float32 end_speed              # m/s
float32 max_speed              # m/s
float32 forward_displacement   # m, +x forward
float32 lateral_displacement   # m, +y left
float32 heading_change_deg     # degrees, left positive
float32 distance               # m along the window
string sustained_yaw           # "left", "right" or ""
float32 horizon_heading_change_deg  # heading after the whole 5 s future (tells U-turns early)
