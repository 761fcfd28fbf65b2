# Six vehicles in the plane: per axis position, velocity and an acceleration that follows the
# command through a first-order lag of 0.3 s (the `vehicle` model). Algorithm 1 is for the double
# integrator only, so K and T come from
#   sample-consensus synthesize --model vehicle --time-constant 0.3 --hmax 0.5 --lambda-min 0.5 --lambda-max 4 --json
# (certified rate 0.229 /s); the supervisor checks them against the region before the run.
/**:
  ros__parameters:
    agents: 6
    dimensions: 2
    hmax: 0.5                 # s
    lambda_min: 0.5
    lambda_max: 4.0
    switch_every: 10          # samples
    steps: 300
    seed: 7
    topology_file: ""
    initial_position_spread: 2.0              # m
    initial_velocity_spread: 0.5              # m/s
    model: vehicle
    time_constant: 0.3        # s
    gain: [0.20492399074250706, 0.9932243354128129, 0.28089851359936324]
    transform: [5.649069975985311, 0.0, 0.0,
                -2.1047846486440456, 3.864077383009456, 0.0,
                2.873832513059522, -12.797998550105703, 3.667153529502433]
