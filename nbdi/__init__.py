"""nbdi: skill-based RL from task-agnostic demonstrations with novelty-based decision points."""

__version__ = "0.1.0"
