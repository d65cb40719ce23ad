image: frames_scatter24_r1.pgm
resolution: 0.1
origin: [-2.6999999999999993, -3.1999999999999993, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
