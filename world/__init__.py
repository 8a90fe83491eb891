"""The world: physics, sensors and referee of the prioritized transportation problem, and its Zenoh node."""
