# The paper's Example 1: h_k drawn from (0, 3) s, lambda in [0.3, 6], one of a fixed set of
# topologies picked at random every 50th sample. Usable as a ROS 2 --params-file.
/**:
  ros__parameters:
    agents: 6
    dimensions: 1
    hmax: 3.0                 # s
    lambda_min: 0.3
    lambda_max: 6.0
    switch_every: 50          # samples
    steps: 1000
    seed: 1
    topology_file: example1_topologies.yaml   # relative to this file
    initial_position_spread: 1.0              # m
    initial_velocity_spread: 1.0              # m/s
