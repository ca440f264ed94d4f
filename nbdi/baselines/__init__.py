"""Baselines the paper compares NBDI's terminations against."""
