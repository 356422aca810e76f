# Thesis case 3 (band), Table 4.3; built to a 75 mm reference radius.
clad_height_mm: 1.5
clad_width_mm: 10.0
max_pitch_mm: 8.25
clad_orientation_deg: 60
cross_hatching: false
layer_offset: 0
path_segment_min_mm: 3.0
path_segment_max_mm: 5.0
min_clad_length_mm: 3.0
surface_side: external
processing_system: CYL
build_target_mm: 75
tilt_limit_deg: 30
speed_nominal_mm_s: 3.23
speed_min_mm_s: 3.0
speed_max_mm_s: 21.26
transition_speed_mm_s: 100
