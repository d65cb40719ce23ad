"""usar-swarm: a multi-robot Urban Search and Rescue exploration simulator.

The project reproduces and extends one thesis, "A realistic Simulator in Search and Rescue",
which the code calls **the seed** (its sections and tables as "seed §4.3.3", "the seed's
Table 4"). The seed built a Gazebo/ROS simulator for training MADE-Net (Tan, Pizarro Bejarano,
Nejat: a multi-agent deep-RL policy that assigns exploration goals under poor communication):
Clearpath Jackal robots with a ZED2 stereo camera and a VLP-16 lidar, RTAB-Map SLAM, move_base
with an A* global and a DWA local planner, map merging between robots within 5 m and in line of
sight, and MADE-Net picking each robot's goals. It was validated on 60 trials (three team start
positions, teams of 2 to 6 robots, worlds of 20, 30, 40 and 60 m), each run until the team had
explored 95 % of the world; its Table 4 gives the exploration times, the figures this project
sets out to beat. Here the same pipeline runs on PyBullet, KISS-ICP, an occupancy grid, A* and
DWA, with a simulated radio, and Zenoh keys over which an external policy (MADE-Net or any
other) assigns the goals.

The top level has three packages: this one, and the two processes of a run, ``world_server``
(one per world) and ``robot_agent`` (one per robot). Inside this one, ``usar_swarm.base`` is
what every process shares (config models, messages and their codec, keys, transport, comm
models, metrics) and ``usar_swarm.apps`` are the applications a user runs (CLI, launcher,
evals, experiments, benchmark, policy env). The rule: ``base`` <- ``world_server``,
``robot_agent`` <- ``apps``, never the other way.
"""

__version__ = "0.1.0"
