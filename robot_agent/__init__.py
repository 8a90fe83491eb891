"""A robot's brain: behaviour-based controller with Q-learning task selection, and its Zenoh node."""
