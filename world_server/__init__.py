"""World server: PyBullet physics, sensors, ground truth and the comm link model."""
