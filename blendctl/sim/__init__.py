"""The MuJoCo world: robot, tools, fixtures and ground truth. Knows nothing of control."""
