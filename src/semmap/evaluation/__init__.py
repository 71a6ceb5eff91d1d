"""Metrics (confusion matrices, trajectories, maps), reports and figures."""
