"""mujoco-warp environments: robots (``envs.robots``), shared physics settings (``envs.physics``)."""
