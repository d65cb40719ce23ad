"""World server: PyBullet physics, sensors, ground truth and the comm link model.

It plays the part Gazebo plays in the seed, the thesis "A realistic Simulator in Search and
Rescue" that this project reproduces (see ``usar_swarm``): the seed's validation worlds
(20 to 60 m, obstacles and terrain), Jackal robots with a VLP-16 lidar and a ZED2 camera, and
the seed's rule for when two robots can talk (within 5 m and in line of sight), plus the
ground truth the agents never see: coverage, trajectories and the time the team reaches the
seed's 95 % target.
"""
