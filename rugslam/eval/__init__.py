"""Metrics: trajectories, tracking, prediction, map quality."""
