# The paper's Example 2: 100 agents, h_k drawn from (0, 1) s, lambda in [5, 60], a fresh random
# balanced topology inside the region every 50th sample. Usable as a ROS 2 --params-file.
/**:
  ros__parameters:
    agents: 100
    dimensions: 1
    hmax: 1.0                 # s
    lambda_min: 5.0
    lambda_max: 60.0
    switch_every: 50          # samples
    steps: 1000
    seed: 1
    topology_file: ""         # empty: random topologies inside the region
    initial_position_spread: 1.0              # m
    initial_velocity_spread: 1.0              # m/s
