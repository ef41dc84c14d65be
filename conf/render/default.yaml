# Offscreen MuJoCo rendering of a rollout (envs/video.py): trackrl.play's play.mp4 and the training
# videos of trackrl.run video=true. MuJoCo's GL backend is MUJOCO_GL (egl | osmesa | glfw), read when
# Python imports mujoco; without a display trackrl picks egl (Mesa's software EGL on a CPU box).
width: 640
height: 480
world: 0                 # which world the video shows
headlight: {ambient: 0.4, diffuse: 0.7}   # the scene has no lights of its own: the camera's headlight
camera:                  # MuJoCo free camera that frames the hand and the target object
  azimuth: 160.0         # degrees about z (160: facing the robot from the front, slightly right)
  elevation: -30.0       # degrees (negative: from above)
  min_distance: 0.5      # m from the look-at point (the hand-object midpoint)
  distance_per_m: 1.0    # + this x the hand-object separation, so both stay in view
  smoothing: 0.2         # per-frame blend towards the new target (1: no smoothing)
markers:
  fingertip_radius: 0.009   # kʳ, the robot's mapped fingertips (blue)
  prediction_radius: 0.007  # Π_h's k̂ʰ for the same step (orange)
  rewarded_only: true       # draw only the rewarded fingertip slots
tensorboard_width: 320   # training videos also go to TensorBoard as animated GIFs of this width
