# semvs-autofocus --beam-output; docs/stage-calibration.md
alpha_rad: 0.003
alpha_std_rad: 3.0e-5
probe_diameter_m: 1.1e-8
probe_diameter_std_m: 1.1e-8
working_distance_m: 0.005
