image: building30_r1.pgm
resolution: 0.1
origin: [-15.0, -15.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
