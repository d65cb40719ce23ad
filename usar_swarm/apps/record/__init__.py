"""Recording, replay, ROS 2 export and the live viewer: clients that attach over Zenoh."""
