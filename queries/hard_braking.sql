-- Hard braking: labelled braking, or slowing by more than 2.5 m/s^2 on average over the 3 s window.
intent = 'braking' OR (has_kinematics AND (speed_start - speed_end) / 3.0 >= 2.5)
