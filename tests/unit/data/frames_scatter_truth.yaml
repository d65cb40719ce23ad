# Start poses of the run that saved frames_scatter24_* and frames_scatter48_* (usar-swarm run
# configs/own_frames.yaml --profile training, lockstep): each robot's map is in the frame of its
# start; x, y (m), yaw (rad). The maps are what r2 and r3 held at 24 s and 48 s.
r1: [-6.5, -5.0, 0.5]
r2: [-5.0, -6.5, 2.4]
r3: [-4.5, -4.5, -2.0]
