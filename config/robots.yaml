# Six robots in the plane for `sample-consensus run config/robots.yaml --plant simulated`: two
# acceleration-commanded, two velocity-commanded and two differential-drive (their hand points
# follow the double integrator). h_k from (0, 0.5) s, lambda in [0.5, 5], a new balanced topology
# every 10 samples; the robots start at rest. Real time: about 40 s. Usable as a --params-file.
/**:
  ros__parameters:
    agents: 6
    dimensions: 2
    hmax: 0.5                 # s
    lambda_min: 0.5
    lambda_max: 5.0
    switch_every: 10          # samples
    steps: 160
    seed: 4
    topology_file: ""
    initial_position_spread: 3.0              # m
    initial_velocity_spread: 0.0              # m/s: robots start at rest
