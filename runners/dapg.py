"""Retargeting + demonstration-guided RL (DAPG; the paper's "Retargeting, followed by demo-guided RL").

Demos: the human sequences retargeted to the robot (:mod:`runners.retarget`, ``retargeted.mcap``),
turned into the env's own (observation, action) pairs by :func:`demo_dataset` — the observation
groups are computed by the env's functions (:func:`envs.observations.policy_obs` /
:func:`~envs.observations.cloud_obs`) on the retargeted state, so the layouts cannot drift:

* ``policy``: retargeted joints, their finite-difference velocities, the previous demo action, the
  palm pose and the mapped fingertips (MuJoCo kinematics, as the env), the goal one-hot (the
  sequence's grasped object id);
* ``cloud``: slot 0 = the grasped object, then the other scene objects in order (zeros if the task has
  more slots than the scene has objects), shown in a random slot order per sequence as the env does
  per episode (``task.cloud_order``), points from :func:`trackrl_core.objects.surface_points` with the
  task's ``num_points``/``cloud_seed`` — the env's clouds — moved by the human object poses;
* action at t: the step to the frame t+1 in the env's convention (:func:`envs.robots.spec.action_to_ctrl`):
  arm (q_{t+1} - q_t) / (arm_speed dt) clipped to [-1, 1], hand absolute [-1, 1] over the ctrl range.

Training (Rajeswaran et al. 2017; mjrl ``dapg.py``): PPO's loss (rsl-rl, unchanged) plus a
behaviour-cloning term on demo pairs, the demos' "advantage" decaying with the iteration k::

    L = L_PPO + w_k * E_demo[-log pi(a_demo | s_demo)],     w_k = lambda0 * lambda1^k

(λ0 = 1.0 — hand_dapg uses 1e-2 —, λ1 = 0.95; docs/reference.md §3). rsl-rl's PPO advantages are normalised to
unit std, the scale mjrl's demo advantage is relative to. Joint optimisation without copying
``PPO.update``: the BC term of a fresh demo minibatch is one of :class:`~runners.ppo.CappedLrPPO`'s
``extra_losses`` (back-propagated from the optimiser's wrapped ``zero_grad``, right before rsl-rl's
``loss.backward()``); the gradients add up, rsl-rl's clipping and step act on the sum.
Optional BC warm start (``warmstart_epochs`` > 0): the actor's normaliser sees the demo observations,
then the actor is fitted to the demos alone before RL. k and the demos' digest go into checkpoints /
run.mcap (``upstream.retargeted``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import torch
from tensordict import TensorDict

from runners.ppo import CappedLrPPO
from trackrl_core.errors import ArtifactError, ConfigError, DataError


def bc_weight(iteration: int, lambda0: float, lambda1: float) -> float:
    """DAPG's demo weight λ0·λ1^k at iteration k."""
    return float(lambda0) * float(lambda1) ** int(iteration)


def demo_actions(robot, ctrl: np.ndarray, dt: float) -> np.ndarray:
    """Actions a_t [T-1, n_a] that take the servo targets ctrl_t to ctrl_{t+1} (env convention)."""
    n_arm = len(robot.arm_actuators)
    low, high = robot.ctrl_range[:, 0], robot.ctrl_range[:, 1]
    arm = (ctrl[1:, :n_arm] - ctrl[:-1, :n_arm]) / (robot.arm_speed * dt)
    hand = 2.0 * (ctrl[1:, n_arm:] - low[n_arm:]) / (high[n_arm:] - low[n_arm:]) - 1.0
    return np.clip(np.concatenate([arm, hand], axis=1), -1.0, 1.0).astype(np.float32)


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def demo_dataset(env, demos: dict, where: str, max_error_mm: float = 50.0) -> tuple[TensorDict, torch.Tensor, dict]:
    """(obs TensorDict {policy, cloud} [M, ...], actions [M, n_a], info) from ``demos.npz`` arrays."""
    from envs import observations
    from trackrl_core.objects import object_name, surface_points

    robot, dev = env.robot, env.device
    fps, dt = float(demos["fps"]), float(env.control_dt)
    if abs(fps * dt - 1.0) > 1e-3:
        raise DataError(f"{where}: demos are at {fps:g} fps but the env acts every {dt:g} s; "
                        f"rebuild stage 1 with preprocess.fps={1.0 / dt:g}")
    n_q = len(robot.arm_joints + robot.hand_joints)
    if demos["qpos"].shape[1] != n_q or demos["ctrl"].shape[1] != robot.num_actions:
        raise ArtifactError(f"{where}: demos have {demos['qpos'].shape[1]} joints / {demos['ctrl'].shape[1]} "
                            f"actuators, robot {robot.name} has {n_q} / {robot.num_actions}")
    starts = demos["seq_start"].astype(np.int64)
    n_seq = len(starts) - 1
    train = demos["seq_split"] == 0
    good = demos["seq_error_mm"] <= float(max_error_mm)
    keep = np.flatnonzero(train & good)
    if len(keep) == 0:
        raise DataError(f"{where}: no demos for robot {robot.name}: {n_seq} sequences, {int(train.sum())} in the "
                        f"train split, {int((train & good).sum())} of them with fingertip error <= "
                        f"max_error_mm={max_error_mm:g} (errors: {np.round(demos['seq_error_mm'], 1).tolist()[:8]})")
    task = env.cfg["task"]
    own = [term.name for term in env.task_obs["policy"]]
    if own:   # e.g. lift_throw's bin: the human demos hold no such thing
        raise ArtifactError(f"{where}: task {task.get('name')} gives its policy its own observations {own}, which "
                            f"the retargeted human demos cannot fill; DAPG runs on tasks without them")
    n_obj, n_pts = int(env.object_clouds.shape[1]), int(env.object_clouds.shape[2])
    seed = int(task.get("cloud_seed", 0))
    points: dict[int, np.ndarray] = {}
    rng = np.random.default_rng(seed)  # the env shows clutter slots in a random order per episode: so do we
    rows = {k: [] for k in ("qpos", "qvel", "prev", "palm_pos", "palm_quat", "fingertips", "goal", "cloud", "order",
                            "action")}
    for s in keep:
        a, b = int(starts[s]), int(starts[s + 1])
        if b - a < 2:
            continue
        act = demo_actions(robot, demos["ctrl"][a:b], dt)                          # [L-1, n_a]
        prev = np.concatenate([np.zeros_like(act[:1]), act[:-1]])
        goal = int(demos["seq_goal"][s])
        cloud = np.zeros((b - a - 1, n_obj, n_pts, 3), np.float32)
        scene_ids = [int(i) for i in demos["seq_object_ids"][s]]
        order = [goal] + [i for i in scene_ids if i > 0 and i != goal]     # slot 0 = the grasped object
        for slot, obj in enumerate(order[:n_obj]):
            if obj not in points:
                points[obj] = surface_points(object_name(int(obj)), n_pts, seed)
            k = scene_ids.index(obj)
            rot = _quat_matrix(demos["object_quat"][a:b - 1, k])                  # [L-1, 3, 3]
            cloud[:, slot] = np.einsum("tij,pj->tpi", rot, points[obj]) + demos["object_pos"][a:b - 1, k, None]
        rows["qpos"].append(demos["qpos"][a:b - 1])
        rows["qvel"].append(demos["qvel"][a:b - 1])
        rows["prev"].append(prev)
        rows["palm_pos"].append(demos["palm_pos"][a:b - 1])
        rows["palm_quat"].append(demos["palm_quat"][a:b - 1])
        rows["fingertips"].append(demos["fingertips"][a:b - 1])
        rows["goal"].append(np.full(b - a - 1, goal))
        rows["cloud"].append(cloud)
        rows["order"].append(np.tile(rng.permutation(n_obj), (b - a - 1, 1)))
        rows["action"].append(act)
    if not rows["action"]:
        raise DataError(f"{where}: no demos for robot {robot.name}: the {len(keep)} kept sequences are shorter "
                        f"than 2 frames (no (obs, action) pair)")
    t = {k: torch.as_tensor(np.concatenate(v), device=dev) for k, v in rows.items()}
    state = SimpleNamespace(robot_qpos=t["qpos"].float(), robot_qvel=t["qvel"].float(), prev_action=t["prev"].float(),
                            palm_pos=t["palm_pos"].float(), palm_quat=t["palm_quat"].float(),
                            keypoints=t["fingertips"].float(),
                            goal_label=t["goal"].long(), object_clouds=t["cloud"].float(), num_envs=len(t["qpos"]),
                            num_actions=robot.num_actions)
    state.qpos, state.task = state.robot_qpos, SimpleNamespace(cloud_order=t["order"].long())
    state.task_obs = {"policy": [], "critic": []}
    obs = TensorDict({"policy": observations.policy_obs(state), "cloud": observations.cloud_obs(state)},
                     batch_size=[state.num_envs], device=dev)
    live = env.get_observations()
    for g in ("policy", "cloud"):
        if obs[g].shape[1] != live[g].shape[1]:
            raise ArtifactError(f"{where}: demo '{g}' observations have width {obs[g].shape[1]}, the env's "
                                f"{live[g].shape[1]} (task {task.get('name')}, robot {robot.name})")
    clipped = float((t["action"][:, :len(robot.arm_actuators)].abs() >= 1.0).float().mean())
    info = {"pairs": int(len(t["action"])), "sequences": int(len(keep)), "arm_action_clipped": clipped}
    return obs, t["action"].float(), info


class DAPGPPO(CappedLrPPO):
    """CappedLrPPO + DAPG's decaying behaviour-cloning term (see module docstring)."""

    def __init__(self, *args, demos: dict | None = None, lambda0: float = 1.0, lambda1: float = 0.95,
                 bc_batch_size: int = 4096, warmstart_epochs: int = 0, warmstart_lr: float = 1e-3,
                 max_error_mm: float = 50.0, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if not (lambda0 >= 0.0 and 0.0 <= lambda1 <= 1.0):
            raise ConfigError(f"reward.algorithm: need lambda0 >= 0 and 0 <= lambda1 <= 1, got {lambda0}, {lambda1}")
        self.demo_cfg = dict(demos or {})
        self.lambda0, self.lambda1 = float(lambda0), float(lambda1)
        self.bc_batch_size, self.max_error_mm = int(bc_batch_size), float(max_error_mm)
        self.warmstart_epochs, self.warmstart_lr = int(warmstart_epochs), float(warmstart_lr)
        self.bc_iteration = 0
        self.demo_obs = self.demo_actions = None
        self.upstream: dict = {}
        self._bc_stats: list[float] = []
        self.extra_losses["bc_weighted"] = self._bc_term       # after "bounds", which reads this minibatch's means

    @staticmethod
    def construct_algorithm(obs, env, cfg, device):
        alg = CappedLrPPO.construct_algorithm(obs, env, cfg, device)
        if not isinstance(alg, DAPGPPO):
            raise ConfigError("DAPGPPO.construct_algorithm: algorithm.class_name must be runners.dapg:DAPGPPO")
        alg.attach_demos(env)
        if alg.warmstart_epochs > 0:
            alg.warm_start()
        return alg

    # ------------------------------------------------------------ demos
    def attach_demos(self, env) -> None:
        from trackrl_core.artifacts import Artifact
        from runners.retarget import DEMOS, SCHEMA_VERSION, STAGE, retargeted_artifact

        c = self.demo_cfg
        if c.get("artifact"):
            art = Artifact(c["artifact"], stage=STAGE, schema_version=SCHEMA_VERSION)
        else:
            missing = [k for k in ("source", "preprocess") if k not in c]
            if missing:
                raise ConfigError(f"reward.algorithm.demos: give `artifact` (a retargeted.mcap) or the stage-1 "
                                  f"groups {missing} (conf/reward/dapg.yaml interpolates them)")
            art = retargeted_artifact({**c, "robot": env.cfg["robot"]}, device=str(env.device))
        robot_name = (art.meta.config.get("robot") or {}).get("name")
        if robot_name != env.robot.name:
            raise ArtifactError(f"{art.path}: demos retargeted to robot '{robot_name}', the env runs '{env.robot.name}'")
        obs, actions, info = demo_dataset(env, art.arrays(DEMOS), str(art.path), self.max_error_mm)
        self.demo_obs, self.demo_actions = obs.to(self.device), actions.to(self.device)
        self.demo_info = info
        self.upstream = {"retargeted": art.digest}
        print(f"[trackrl] DAPG demos: {info['pairs']} (obs, action) pairs from {info['sequences']} sequences; "
              f"{100 * info['arm_action_clipped']:.1f}% of arm actions clipped")

    def bc_loss(self, batch_size: int | None = None) -> torch.Tensor:
        """-mean log pi(a_demo | s_demo) on a random demo minibatch."""
        n = self.demo_actions.shape[0]
        idx = torch.randint(0, n, (min(n, batch_size or self.bc_batch_size),), device=self.device)
        self.actor(self.demo_obs[idx], stochastic_output=True)
        return -self.actor.get_output_log_prob(self.demo_actions[idx]).mean()

    def _bc_term(self) -> torch.Tensor | None:
        """w_k * BC loss on a fresh demo minibatch (None without demos or with λ0 = 0)."""
        if self.demo_actions is None or self.lambda0 <= 0:
            return None
        loss = self.bc_loss()
        self._bc_stats.append(float(loss.detach()))
        return bc_weight(self.bc_iteration, self.lambda0, self.lambda1) * loss

    def warm_start(self) -> None:
        """Fit the actor to the demos alone (after showing its normaliser the demo observations)."""
        self.actor.update_normalization(self.demo_obs)
        opt = torch.optim.Adam(self.actor.parameters(), lr=self.warmstart_lr)
        steps = max(1, self.demo_actions.shape[0] // self.bc_batch_size)
        for _ in range(self.warmstart_epochs * steps):
            loss = self.bc_loss()
            opt.zero_grad()
            loss.backward()
            opt.step()
        print(f"[trackrl] DAPG warm start: {self.warmstart_epochs} epochs, BC loss {float(loss.detach()):.3f}")

    # ----------------------------------------------------------- update
    def update(self) -> dict[str, float]:
        self._bc_stats = []
        losses = super().update()
        losses["bc"] = float(np.mean(self._bc_stats)) if self._bc_stats else 0.0
        losses["bc_weight"] = bc_weight(self.bc_iteration, self.lambda0, self.lambda1)
        self.bc_iteration += 1
        return losses

    def save(self) -> dict:
        out = super().save()
        out["dapg_iteration"] = self.bc_iteration
        return out

    def load(self, loaded_dict: dict, load_cfg: dict | None, strict: bool) -> bool:
        self.bc_iteration = int(loaded_dict.get("dapg_iteration", 0))
        return super().load(loaded_dict, load_cfg, strict)
