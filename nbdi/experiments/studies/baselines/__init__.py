"""The baselines study (:mod:`.study`) and the modules that make its pages."""
