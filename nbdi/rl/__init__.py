"""Downstream RL (SPEC stages 5-6): one SAC learner for flat SAC (actions, entropy, k = 1) and
skill-space SAC on the semi-MDP (skills z, KL to the skill prior, variable skill length k)."""
