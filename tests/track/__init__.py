"""Tests of pipeline.track and pipeline.metrics.tracking."""
