# Physics of TrackEnv. Released code: sim dt 1/120 s, control every 6 sim steps -> 20 Hz.
dt: 0.008333333333333333
decimation: 6
nconmax: 64      # contacts per world (mujoco-warp 4.0: per world; FACTS §7)
njmax: 512       # constraint rows per world; a world that overflows is reset and counted
capture: true    # one warp graph per control step (CPU and CUDA)
