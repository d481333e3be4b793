"""Multi-target tracking: nearest-neighbour (dissertation) and constant-velocity Kalman trackers."""
