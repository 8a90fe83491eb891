"""The world as a multi-agent reinforcement-learning environment (PettingZoo), with an example learner and its bench."""
