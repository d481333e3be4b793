"""Simulators: pedestrian trajectories and physically grounded ultrasonic frames with ground truth."""
