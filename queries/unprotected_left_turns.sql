-- Left turns at intersections: the route says GO_LEFT and the ego really turns left (the unprotected ones are most of them in WOD-E2E's Intersections cluster).
intent = 'turning_left' AND route_command = 'GO_LEFT'
