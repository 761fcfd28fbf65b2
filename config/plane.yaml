# Eight agents in the plane (each axis a double integrator), random balanced topologies inside
# lambda in [0.5, 8], a new one every 20 samples, h_k from (0, 1) s. Usable as a --params-file.
/**:
  ros__parameters:
    agents: 8
    dimensions: 2
    hmax: 1.0                 # s
    lambda_min: 0.5
    lambda_max: 8.0
    switch_every: 20          # samples
    steps: 400
    seed: 3
    topology_file: ""
    initial_position_spread: 5.0              # m
    initial_velocity_spread: 1.0              # m/s
