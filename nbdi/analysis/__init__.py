"""Analyses: exact termination improvement, heatmaps and other pictures of the pipeline."""
