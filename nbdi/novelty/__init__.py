"""Novelty measures: count-based (discrete, exact) here; the ICM module joins later."""
