"""covermarl: multi-agent coverage path planning with reinforcement learning."""

__version__ = "0.1.0"
