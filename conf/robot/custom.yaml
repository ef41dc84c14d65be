# A robot read from an MJCF file (envs/robots/custom.py):
#   robot=custom robot.mjcf=/path/robot.xml 'robot.keypoints=[{human: thumb, sites: [th_tip]}, ...]'
# The file needs an 'arm_base' body under the world body; every actuator is an action.
name: custom
module: envs.robots.custom   # the robot's code: make_robot(cfg) and KEYS (envs/robots/registry.py)
mjcf: ???                        # required: path to the MJCF file
arm_joints: [arm_joint1, arm_joint2, arm_joint3, arm_joint4, arm_joint5, arm_joint6, arm_joint7]
home_qpos: {}                    # joint -> angle; unlisted joints home at 0
arm_speed: 0.5
max_lr: 5.0e-3
palm_body: palm
keypoints: []                    # required: 5 slots {human, sites, rewarded} in order thumb..little
