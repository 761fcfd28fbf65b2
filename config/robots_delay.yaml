# config/robots.yaml with a certificate that covers the robots' command delay: intervals from
# [h_min, hmax) = [0.25, 0.5) s and input delays up to 45 ms, for which Algorithm 1's gain is
# certified (up to 46.9 ms: `sample-consensus certify --config config/robots_delay.yaml
# --max-input-delay`). `run config/robots_delay.yaml --plant simulated` checks it before the start
# and the summary says whether the delays measured stayed inside. Usable as a --params-file.
/**:
  ros__parameters:
    agents: 6
    dimensions: 2
    hmax: 0.5                 # s
    lambda_min: 0.5
    lambda_max: 5.0
    switch_every: 10          # samples
    steps: 160
    h_min: 0.25               # s: intervals from [0.25, 0.5)
    input_delay: [0.0, 0.045] # s: the command delay the certificate covers
    seed: 4
    topology_file: ""
    initial_position_spread: 3.0              # m
    initial_velocity_spread: 0.0              # m/s: robots start at rest
