"""Metrics: tracking (library wrapper) and prediction (RMSE, hit rate)."""
