"""The four tasks (grasp_lift, grasp_lift_clutter, lift_throw, cabinet): one module (``make_task``
and ``KEYS``) + one yaml each, found by :mod:`envs.tasks.registry`; scene builders in :mod:`envs.tasks.scene`, the task interface
and shared object-task logic in :mod:`envs.tasks.base`."""
