image: frames_scatter24_r2.pgm
resolution: 0.1
origin: [-7.6, -14.3, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
