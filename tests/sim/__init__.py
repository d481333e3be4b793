"""Tests of the simulators (trajectories, frames, sessions, sample sessions)."""
