# Every physics parameter of trackrl, in one place: TrackEnv composes this group and envs/physics.py
# loads this same file as the default for every scene (robot checks, scripted grasps, the grasp
# check). docs/physics.md says why each value was chosen.
# Released code: IsaacGym sim dt 1/120 s, control every 6 sim steps -> 20 Hz.
dt: 0.008333333333333333
decimation: 6
integrator: implicitfast   # servo damping integrated implicitly (MuJoCo mjINT_*)
cone: pyramidal
solver: newton
iterations: 20
ls_iterations: 20
gravity: [0.0, 0.0, -9.81]
# Contacts. solref (timeconst, dampratio); MuJoCo raises timeconst to 2*dt (17 ms at dt 1/120).
# solimp (dmin, dmax, width, midpoint, power).
solref: [0.01, 1.0]
solimp: [0.95, 0.99, 0.001, 0.5, 2.0]
# Per geom kind: friction (sliding, torsional, rolling), condim, priority. Of two touching geoms
# the higher priority one sets friction and condim; objects win, so the task's friction
# randomisation is the friction of every contact an object makes.
contact:
  hand: {friction: [1.0, 0.005, 0.0001], condim: 4, priority: 1}
  arm: {friction: [0.8, 0.005, 0.0001], condim: 3, priority: 0}
  object: {friction: [1.0, 0.005, 0.0001], condim: 4, priority: 2}
  world: {friction: [0.8, 0.005, 0.0001], condim: 3, priority: 0}
# Joint-equality couplings (SVH followers): stiffer than contacts so followers hold k*leader.
coupling_solref: [0.005, 1.0]
coupling_solimp: [0.99, 0.999, 0.0001, 0.5, 2.0]
# Joint range limits of the robots: as stiff as contacts (MuJoCo's default is 0.02 s).
limit_solref: [0.01, 1.0]
limit_solimp: [0.95, 0.99, 0.001, 0.5, 2.0]
nconmax: 64      # contacts per world (mujoco-warp 4.0: per world)
njmax: 512       # constraint rows per world; a world that overflows is reset and counted
capture: true    # one warp graph per control step (CPU and CUDA)
