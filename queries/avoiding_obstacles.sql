-- Steering around an obstacle in or near the lane (parked car, debris, construction).
intent = 'avoiding_obstacle'
