"""Robot agent: one process per robot (SLAM, mapping, navigation, radio, behaviour)."""
