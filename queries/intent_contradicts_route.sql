-- The ego turns against the routing command: turning or changing lanes one way while the route says the other (or says straight).
(route_command = 'GO_LEFT' AND intent IN ('turning_right', 'lane_change_right'))
OR (route_command = 'GO_RIGHT' AND intent IN ('turning_left', 'lane_change_left'))
OR (route_command = 'GO_STRAIGHT' AND intent IN ('turning_left', 'turning_right', 'u_turn'))
