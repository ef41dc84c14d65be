"""What a task is to :class:`envs.env.TrackEnv`, and the shared logic of the table-object tasks.

A task is one module defining ``make_task(cfg)`` -> :class:`Task` and ``KEYS``, the rules of its
yaml's keys (:mod:`trackrl_core.config_schema`; those every task shares: :data:`TASK_KEYS`, those of
the object tasks: :data:`OBJECT_TASK_KEYS`), plus one yaml ``conf/task/<name>.yaml`` (the yaml's
``module`` names the module: the built-in ones are ``envs/tasks/<name>.py``), which also names
the task's own observation terms (``observations.policy`` / ``observations.critic``, appended to the
env's shared groups: :mod:`envs.observations`), termination terms (``terminations``: failures
that end an episode, each ``f(env) -> bool [N]``, logged as ``Episode/fail_<name>``) and the reward
terms of its ``dense_terms`` / ``task_terms`` sets (:mod:`envs.rewards`), all loaded and checked by
:mod:`envs.terms`. A term only this task uses lives in its module (``envs.tasks.cabinet:drawer_open``).
The env calls, in order:

``build(scene)`` add the task's bodies to the scene spec (the robot is attached already);
``bind(env)`` after compiling: look up ids, allocate [N, ...] state tensors on ``env.device``;
``reset(env, ids)`` sample the new episode of worlds ``ids`` (object choice, poses, bin ...) by
    writing into the env's qpos / mocap / per-world model views — only those rows (draws with
    :func:`sample_uniform` or ``env.gen``, so a seed replays them);
``after_reset(env, ids)`` once the env has run kinematics on the reset worlds: what is measured
    from their new poses (the target's initial COM, the goal) and the derived state;
``update(env)`` after each control step: derived state (``object_pos`` ... ``near_goal``) and
    ``success`` (bool [N]); failures are the yaml's termination terms (:mod:`envs.terminations`),
    time-outs are the env's.
``critic_state()`` -> [N, D]: what the task remembers of the episode (the hold counter; object
    tasks: the target's initial position, which ``lifted`` is measured from), appended to the
    critic's observation like a stateful reward term's (:func:`envs.observations.critic_state`).

State every task exposes for observations, rewards and logging (shapes with O object slots):
``object_pos/quat/linvel/angvel`` [N, O, 3/4/3/3] (slot 0 = target; positions are COMs),
``target_pos`` [N, 3], ``target_init_pos`` [N, 3], ``goal_pos`` [N, 3], ``goal_dist`` [N],
``lifted`` [N] bool, ``near_goal`` [N] bool, ``fingertip_dist`` [N, 5], ``hold`` [N] (consecutive
near-goal steps), ``cloud_local`` [N, O, P, 3],
``cloud_order`` [N, O] (the slot shown at each position of the policy's ``cloud`` group: a random
permutation per episode when O > 1, so the policy must find the target by its label and shape).
"""

from __future__ import annotations

import functools

import numpy as np
import torch

from envs import pregrasp
from envs.observations import quat_rotate
from envs.tasks import scene
from trackrl_core.config_schema import OPT, C, F, Fs, I, M, Pos, S, Seed, Ss, shared

# The keys every task's yaml holds (conf/task/_base.yaml and the task's own), relative to ``task``:
# checked when the config is composed (trackrl_core.validation) and when the registry builds the task.
TASK_KEYS = (
    S("name"), Pos("hold_seconds"), M("observations"), M("terminations"),   # their terms: envs/terms.py loads them
    *shared("conf/task/_base.yaml", I("num_points", 1), Seed("cloud_seed"),
            Fs("table_half", 0.0, length=2, lo_open=True)),
    *[r for g in ("dense_terms", "task_terms") for r in (S(f"{g}.*.func"), F(f"{g}.*.weight"))],
    # domain randomisation, opt-in per kind (read by envs/env.py: an absent kind is none)
    F("randomize.arm_noise", 0.0, **OPT), F("randomize.arm_noise_range", 0.0, 1.0, **OPT),
    Fs("randomize.friction_scale", 0.0, length=2, lo_open=True, ordered=True, **OPT),
    Fs("randomize.mass_scale", 0.0, length=2, lo_open=True, ordered=True, **OPT),
    *pregrasp.KEYS,
)
# ObjectTask's (conf/task/_objects.yaml and the task's own)
OBJECT_TASK_KEYS = TASK_KEYS + (
    Fs("spawn_low", length=2, at_most="spawn_high"), Fs("spawn_high", length=2),
    *shared("conf/task/_objects.yaml", Ss("objects"), C("collision", "hull", "box"), I("hull_max_vertices", 4),
            Fs("yaw_range", length=2, ordered=True), Pos("success_tolerance"), F("lift_height", 0.0)),
)
# an object task that keeps ObjectTask.goal_for (the goal: the target's COM lifted to goal_height)
LIFT_TASK_KEYS = OBJECT_TASK_KEYS + (F("goal_height", 0.0),)
# several objects (num_objects > 1) spawn in distinct cells of a grid (ObjectTask.sample_xy)
GRID_SPAWN_KEYS = (Pos("cell"), F("jitter", 0.0))


@functools.lru_cache(maxsize=64)
def _bounds(low: tuple, high: tuple, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """Sampling bounds on the device, uploaded once (an upload in every reset would sync a CUDA step)."""
    return (torch.tensor(low, dtype=torch.float32, device=device),
            torch.tensor(high, dtype=torch.float32, device=device))


def sample_uniform(env, low, high, shape: tuple) -> torch.Tensor:
    """[*shape, len(low)] values drawn uniformly in the box ``low``..``high`` (sequences of equal
    length) from the env's generator ``env.gen`` (seeded by the config's ``seed``): what a task's
    :meth:`Task.reset` draws an episode's poses and goals with, so that a seed replays them."""
    low, high = _bounds(tuple(low), tuple(high), torch.device(env.device))
    return low + (high - low) * torch.rand(*shape, low.numel(), generator=env.gen, device=env.device)


class Task:
    """The yaml holds the only value of every key the class indexes; the task module's ``KEYS``
    declare them, so a yaml that lacks one (say, a user's task without the shared defaults) is
    refused by name before the task is built, not a KeyError later."""
    num_objects = 1

    def __init__(self, cfg: dict):
        self.cfg = cfg
        self.name = cfg["name"]

    def build(self, spec) -> None:
        raise NotImplementedError

    def bind(self, env) -> None:
        n, o, dev = env.num_envs, self.num_objects, env.device
        z = lambda *s: torch.zeros(n, *s, device=dev)
        self.object_pos, self.object_quat = z(o, 3), z(o, 4)
        self.object_linvel, self.object_angvel = z(o, 3), z(o, 3)
        self.target_pos, self.target_init_pos, self.goal_pos = z(3), z(3), z(3)
        self.goal_dist, self.fingertip_dist = z(), z(5)
        self.lifted = torch.zeros(n, dtype=torch.bool, device=dev)
        self.near_goal = torch.zeros_like(self.lifted)
        self.success = torch.zeros_like(self.lifted)
        self.hold = torch.zeros(n, dtype=torch.long, device=dev)
        self.cloud_order = torch.arange(o, device=dev).repeat(n, 1)
        self.hold_steps = max(1, int(round(float(self.cfg["hold_seconds"]) / env.control_dt)))

    def reset(self, env, ids: torch.Tensor) -> None:
        """Start a new episode in worlds ``ids``: write their initial state into the env's qpos /
        mocap / per-world model views (the env resets the robot; kinematics is not run yet)."""
        self.hold[ids] = 0

    def after_reset(self, env, ids: torch.Tensor) -> None:
        """Called by the env after :meth:`reset` once kinematics of the reset worlds has run (body
        and site poses, ``env.keypoints``, are those of the new qpos), before the reward terms are
        reset: record what is measured from the new poses (``target_init_pos``, ``goal_pos``) and
        refresh the derived state the observations and rewards read. The base task has none."""

    def update(self, env) -> None:
        self.hold = torch.where(self.near_goal, self.hold + 1, torch.zeros_like(self.hold))
        self.success = self.hold >= self.hold_steps

    def critic_state(self) -> torch.Tensor:
        """[N, 1]: the hold counter as a fraction of the steps success needs."""
        return (self.hold.float() / self.hold_steps)[:, None]


class ObjectTask(Task):
    """Objects on the table (grasp_lift, clutter, throw): slot 0 is the target."""

    def __init__(self, cfg: dict):
        super().__init__(cfg)
        self.assets = scene.object_assets(cfg["objects"], int(cfg["num_points"]), int(cfg["cloud_seed"]),
                                          int(cfg["hull_max_vertices"]))
        self.collision = str(cfg["collision"])

    def build(self, spec) -> None:
        scene.add_table(spec, self.cfg["table_half"])
        scene.add_objects(spec, self.assets, self.num_objects, self.collision)

    def bind(self, env) -> None:
        super().bind(env)
        m, dev = env.mj_model, env.device
        self.body_list = [m.body(f"object_{k}").id for k in range(self.num_objects)]
        self.body_ids = torch.tensor(self.body_list, device=dev)
        self.geom_ids = [m.geom(f"object_{k}_geom").id for k in range(self.num_objects)]
        self.qadr = [int(m.jnt_qposadr[m.joint(f"object_{k}_free").id]) for k in range(self.num_objects)]
        self.vadr = [int(m.jnt_dofadr[m.joint(f"object_{k}_free").id]) for k in range(self.num_objects)]
        table = env.variant_table(self.assets, self.num_objects, self.collision)
        self.variants = {f: torch.as_tensor(v, device=dev) for f, v in table.items()}
        self.points = torch.as_tensor(np.stack([a.points for a in self.assets]), device=dev)
        self.rest_z = torch.tensor([a.rest_z for a in self.assets], device=dev)
        # YCB mesh frames are not centred on the object (the tomato can's centre is 8 cm from its
        # origin): spawn positions are of the bounding-box centre, yaw turns about it
        self.centre_xy = torch.tensor(np.stack([a.box_pos[:2] for a in self.assets]), dtype=torch.float32,
                                      device=dev)
        self.labels = torch.tensor([a.label for a in self.assets], device=dev)
        self.choice = torch.zeros(env.num_envs, self.num_objects, dtype=torch.long, device=dev)
        self.cloud_local = self.points[self.choice]
        self.base_friction = env.model_view("geom_friction")[0, self.geom_ids].clone()
        self.tolerance = float(self.cfg["success_tolerance"])
        self.lift_height = float(self.cfg["lift_height"])
        self.table_half = torch.tensor(self.cfg["table_half"], device=dev)

    # ----------------------------------------------------------------- reset
    def sample_choice(self, env, n: int) -> torch.Tensor:
        k = len(self.assets)
        if k >= self.num_objects:  # distinct objects per world
            return torch.rand(n, k, generator=env.gen, device=env.device).argsort(1)[:, :self.num_objects]
        return torch.randint(0, k, (n, self.num_objects), generator=env.gen, device=env.device)

    def sample_xy(self, env, n: int) -> torch.Tensor:
        """[n, O, 2] spawn positions: uniform in ``spawn_low/high`` (one slot), or distinct cells of a
        ``cell``-spaced grid over that range plus jitter (several slots, so objects do not overlap)."""
        low, high = self.cfg["spawn_low"], self.cfg["spawn_high"]
        if self.num_objects == 1:
            return sample_uniform(env, low, high, (n, 1))
        cell = float(self.cfg["cell"])
        xs = torch.arange(low[0], high[0] + 1e-6, cell, device=env.device)
        ys = torch.arange(low[1], high[1] + 1e-6, cell, device=env.device)
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="ij"), -1).reshape(-1, 2)
        pick = torch.rand(n, len(grid), generator=env.gen, device=env.device).argsort(1)[:, :self.num_objects]
        jitter = float(self.cfg["jitter"])
        return grid[pick] + sample_uniform(env, [-jitter] * 2, [jitter] * 2, (n, self.num_objects))

    def reset(self, env, ids: torch.Tensor) -> None:
        super().reset(env, ids)
        n = len(ids)
        choice = self.sample_choice(env, n)
        self.choice[ids] = choice
        self.cloud_local[ids] = self.points[choice]
        self.cloud_order[ids] = torch.rand(n, self.num_objects, generator=env.gen, device=env.device).argsort(1)
        scene.write_object_variants(env, ids, self.geom_ids, self.body_list, self.variants, choice,
                                    self.base_friction)
        xy = self.sample_xy(env, n)
        yaw_lo, yaw_hi = self.cfg["yaw_range"]
        yaw = sample_uniform(env, [yaw_lo], [yaw_hi], (n, self.num_objects))[..., 0]
        for k in range(self.num_objects):
            a = self.qadr[k]
            c, s_ = torch.cos(yaw[:, k]), torch.sin(yaw[:, k])
            off = self.centre_xy[choice[:, k]]
            env.qpos[ids, a:a + 2] = xy[:, k] - torch.stack([c * off[:, 0] - s_ * off[:, 1],
                                                             s_ * off[:, 0] + c * off[:, 1]], -1)
            env.qpos[ids, a + 2] = self.rest_z[choice[:, k]]
            env.qpos[ids, a + 3:a + 7] = torch.stack([torch.cos(yaw[:, k] / 2), torch.zeros_like(yaw[:, k]),
                                                      torch.zeros_like(yaw[:, k]), torch.sin(yaw[:, k] / 2)], -1)
        env.goal_label[ids] = self.labels[choice[:, 0]]

    def after_reset(self, env, ids: torch.Tensor) -> None:
        """Record the target's initial COM and the goal (:meth:`goal_for`) of the reset worlds."""
        com = env.xipos[ids][:, self.body_ids[0]]
        self.target_init_pos[ids] = com
        self.goal_pos[ids] = self.goal_for(env, ids, com)
        self.update_state(env)

    @property
    def goal_height(self) -> float:
        """The default goal's COM height: only tasks that keep :meth:`goal_for` need ``goal_height``."""
        return float(self.cfg["goal_height"])

    def goal_for(self, env, ids, com):
        goal = com.clone()
        goal[:, 2] = self.goal_height
        return goal

    # ---------------------------------------------------------------- update
    def update_state(self, env) -> None:
        b = self.body_ids
        self.object_pos = env.xipos[:, b]
        self.object_quat = env.xquat[:, b]
        lin = torch.stack([env.qvel[:, v:v + 3] for v in self.vadr], 1)
        ang = torch.stack([env.qvel[:, v + 3:v + 6] for v in self.vadr], 1)
        self.object_linvel, self.object_angvel = lin, ang
        self.target_pos = self.object_pos[:, 0]
        self.goal_dist = torch.linalg.norm(self.target_pos - self.goal_pos, dim=-1)
        self.fingertip_dist = torch.linalg.norm(env.keypoints - self.target_pos[:, None], dim=-1)
        self.lifted = (self.target_pos[:, 2] - self.target_init_pos[:, 2]) > self.lift_height
        self.near_goal = self.goal_dist <= self.tolerance
        origin, quat = env.xpos[:, b], env.xquat[:, b]
        env.object_clouds = quat_rotate(quat[:, :, None], self.cloud_local) + origin[:, :, None]

    def critic_state(self) -> torch.Tensor:
        """[N, 4]: the hold fraction and the target's initial COM (``lifted`` and the lift reward
        measure the height from it)."""
        return torch.cat([super().critic_state(), self.target_init_pos], dim=-1)

    def off_table(self) -> torch.Tensor:
        p = self.object_pos
        out = (p[..., 0].abs() > self.table_half[0]) | (p[..., 1].abs() > self.table_half[1]) | (p[..., 2] < -0.05)
        return out.any(dim=1)

    def update(self, env) -> None:
        self.update_state(env)
        super().update(env)


def off_table(env) -> torch.Tensor:
    """Termination term: an object left the table (``table_half``, or fell below it) before success."""
    return env.task.off_table() & ~env.task.success
