"""Skill models: variable-length NBDI skills and fixed-length SPiRL skills, one code path."""
