"""Robot agent: one process per robot (SLAM, mapping, navigation, radio, behaviour).

An agent knows only what a real robot would: its own sensors, its start pose and what its radio
hears. It stands in for the ROS stack of one Jackal in the seed, the thesis "A realistic
Simulator in Search and Rescue" that this project reproduces (see ``usar_swarm``): KISS-ICP on
the lidar where the seed ran RTAB-Map, an occupancy grid, A* and DWA where the seed ran
move_base, the seed's map exchange between robots in range (seed §4.3.3), and behaviours that
explore on their own or take goals from an external policy, as MADE-Net gave them in the seed.
"""
