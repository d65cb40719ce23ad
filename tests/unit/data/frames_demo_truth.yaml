# T_r1_r2 of the run that saved frames_demo_r1/r2 (usar-swarm run configs/demo.yaml
# --set robots.shared_frame=false --until-coverage 0.95): x, y (m), yaw (rad)
T_r1_r2:
- 0.848528
- -0.848528
- 0.0
