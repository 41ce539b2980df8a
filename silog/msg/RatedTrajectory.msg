# One human-rated candidate future, positions in the ego frame at the rated frame.
float32 score          # 0 (worst) ... 10 (best)
float32 time_step      # s between samples; the first sample is time_step after the frame
float32[] pos_x
float32[] pos_y
float32[] pos_z
