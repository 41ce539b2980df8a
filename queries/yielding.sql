-- Clips where the ego yields: to a pedestrian on the crosswalk, an emergency vehicle, crossing traffic.
intent = 'yielding'
