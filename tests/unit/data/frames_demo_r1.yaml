image: frames_demo_r1.pgm
resolution: 0.1
origin: [-3.6999999999999993, -11.399999999999999, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
