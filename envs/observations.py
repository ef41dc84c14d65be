"""Observation groups of :class:`envs.env.TrackEnv` (the env's stage boundary for rsl-rl).

rsl-rl concatenates each group into one flat [N, D] tensor, so there are three keys (and the
history groups a reward preset asks for, below):

``policy`` [N, Dp] — what the actor sees besides the clouds, in this order:
    robot joint positions (arm then hand joints, rad)        n_q = len(arm_joints + hand_joints)
    robot joint velocities (same order, rad/s)                n_q
    previous action (arm then hand, [-1, 1])                  num_actions
    palm pose: position (3, m, table frame) + quaternion (4, w x y z)
    fingertips: the 5 mapped keypoints (``env.keypoints``, human slot order, m, table frame)   15
    goal label one-hot (NUM_LABELS = 22: 0 none, 1..21 DexYCB ids)
    then the task's own policy terms (its yaml's ``observations.policy``; lift_throw: the bin's
    position, drawn anew each episode)
    Dp = 2 n_q + num_actions + 7 + 15 + 22 + the task terms' widths.
    (Proprioception in the paper's sense: all of it follows from the joint state by forward
    kinematics; the palm and fingertip positions are given explicitly so that a small MLP can relate
    them to the object clouds, which are in the same frame.)
``cloud`` [N, O*P*3] — O object clouds of P points (``trackrl_core.objects.surface_points``, the same
    points stage 1 uses) moved by the current object poses, world (table) frame, flattened object-
    major (object, point, xyz). O = the task's object slots (grasp 1, clutter 3, throw 1, cabinet 1:
    points on the drawer handle and front panel). Clutter shows its slots in a per-episode random
    order (``env.task.cloud_order``): the target is the object the goal label names, not "the first".
    (``env.object_clouds``, for the predictor and rewards, stays in slot order: target first.)
``critic`` [N, Dc] — privileged state for the asymmetric critic:
    per object slot: position (3), quaternion (4), linear velocity (3), angular velocity (3)   13 O
    fingertip-to-target distances (5, human slot order; target = object COM / handle)          5
    goal position (3)                                                                          3
    then the task's own critic terms (``observations.critic``; cabinet: drawer opening and its
    velocity, 2)
    then what the reward remembers (:func:`critic_state`): the episode time log(1 + t/10) (t in
    control steps), the lifted flag, the task's ``critic_state()`` (hold fraction; object tasks: the
    target's initial COM), every stateful reward term's ``critic_state()`` in the preset's order
    (dense: closest fingertip distances so far, lift bonus paid, closest goal distance so far), every
    command's (:mod:`envs.commands`; ours: Π_h's prediction for the next step relative to the
    fingertips now, which r_track will be measured against) and every history group's (amp: the
    fingertip window's older steps, which the next style reward reads)
    Dc = 13 O + 8 + the task terms' widths + 2 + the task's, terms', commands' and histories' state
    widths.  (The PPO stage feeds the critic ``[policy, cloud, critic]``.)
    Why: a reward that pays against per-episode memory (records, one-time bonuses, hold counters)
    makes the return depend on that memory; a critic blind to it averages over it, its value then
    rises with the distance to the object (far states early in an episode still have approach reward
    to come), and γV(s') - V(s) pays the policy for moving away — the IsaacGymEnvs AllegroKuka env
    and the released trackr env give their critics the same items.
History groups (``reward.observations``, for the algorithm; reward=amp): ``fingertip_window``
    [N, W R 3] — :class:`FingertipWindow`, the rewarded fingertips of the last W control steps. The
    env's ``step`` also returns each history group as it was before the step's resets, in
    ``extras["final_obs"]`` (the window a world's episode ended with), and ``extras["nonfinite"]``
    [N] bool, the worlds reset for a non-finite state (reward 0).

A task term is ``f(env, **params) -> [N, ...]`` (flattened to [N, D]) named in the task yaml as
``{func: "module:attr", params: {...}, unit: "..."}`` (``unit`` documents the policy layout that the
ONNX metadata carries); :func:`bind_task_terms` loads each with :func:`envs.terms.load_terms`, which
calls it once when the env is built (its width is measured then).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from envs.terms import OBSERVATION, Term, load_terms, task_yaml
from trackrl_core.errors import ConfigError
from trackrl_core.objects import NUM_LABELS

GROUPS = ("policy", "critic")   # the groups a task adds terms to (the cloud group is the task's clouds)


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors ``v`` [..., 3] by unit quaternions ``q`` [..., 4] (w, x, y, z), broadcasting."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * torch.cross(u.expand_as(v), v, dim=-1)
    return v + w * t + torch.cross(u.expand_as(v), t, dim=-1)


def bind_task_terms(env, cfg: dict) -> dict[str, list[Term]]:
    """The task yaml's ``observations`` ({policy: {name: term}, critic: {...}}) -> {group: [Term]},
    each called once on the env's current state (params checked, width measured)."""
    if not isinstance(cfg, dict) or set(cfg) != set(GROUPS):
        raise ConfigError(f"task.observations ({task_yaml(env)}): expected the groups {list(GROUPS)}, each "
                          f"{{name: {OBSERVATION.form}}}; got {cfg!r}")
    return {group: load_terms(env, cfg[group], OBSERVATION, f"task.observations.{group}", task_yaml(env))
            for group in GROUPS}


def task_values(env, group: str) -> list[torch.Tensor]:
    """The task's terms of ``group``, each [N, width]."""
    return [term(env).reshape(env.num_envs, -1) for term in env.task_obs[group]]


class FingertipWindow:
    """History group ``fingertip_window`` [N, W R 3]: the R rewarded fingertips (``env.keypoints``, m,
    table frame; NaN scrubbed) of the last W = ``steps`` control steps, oldest first, flattened
    (step, fingertip, xyz). A world's window starts filled with its reset fingertips, so right after a
    reset it repeats the first frame. AMP's discriminator reads it (runners/amp.py)."""

    def __init__(self, env, steps: int):
        if int(steps) < 2:
            raise ConfigError(f"reward.observations.fingertip_window.steps={steps}: a window of motion needs at "
                              f"least 2 steps")
        self.env, self.steps = env, int(steps)
        self.slots = env.keypoint_rewarded_ids
        self.buf = env.keypoints[:, None].repeat(1, self.steps, 1, 1)[:, :, self.slots].clone()   # [N, W, R, 3]

    def push(self) -> None:
        """Append the fingertips now (after the physics step, before its resets)."""
        tips = torch.nan_to_num(self.env.keypoints[:, self.slots], 0.0, 0.0, 0.0)
        self.buf = torch.cat([self.buf[:, 1:], tips[:, None]], dim=1)

    def reset(self, env_ids: torch.Tensor) -> None:
        """Fill the windows of reset worlds with their reset fingertips (out of place: the window
        before the reset stays what ``extras["final_obs"]`` returned)."""
        env_ids = torch.as_tensor(env_ids, device=self.env.device, dtype=torch.long)
        if env_ids.numel():
            buf = self.buf.clone()
            buf[env_ids] = self.env.keypoints[env_ids][:, None, self.slots]
            self.buf = buf

    def observation(self) -> torch.Tensor:
        return self.buf.reshape(self.env.num_envs, -1)

    def critic_state(self) -> torch.Tensor:
        """[N, (W-2) R 3]: the steps the next window keeps, relative to the newest (the fingertips now,
        in the policy group) — the next window is these, the newest and the next fingertips."""
        return (self.buf[:, 1:-1] - self.buf[:, -1:]).reshape(self.env.num_envs, -1)


HISTORY_GROUPS = {"fingertip_window": FingertipWindow}


def bind_history_groups(env, cfg: dict | None) -> dict:
    """The preset's ``reward.observations`` ({group: {params}}) -> {group: history}."""
    out = {}
    for name, params in (cfg or {}).items():
        if name not in HISTORY_GROUPS:
            raise ConfigError(f"reward.observations.{name}: unknown observation group (known: {sorted(HISTORY_GROUPS)})")
        try:
            out[name] = HISTORY_GROUPS[name](env, **dict(params or {}))
        except TypeError as e:
            raise ConfigError(f"reward.observations.{name}: bad params {params}: {e}") from None
    return out


def policy_layout(env) -> list[tuple[str, int, str]]:
    """The ``policy`` group's slices in order: (name, width, unit) — the one definition that
    :func:`policy_obs`, :func:`observation_sizes` and the ONNX metadata (runners/export.py) share."""
    n_q, n_a = env.robot_qpos.shape[1], int(env.num_actions)
    return [("joint_pos", n_q, "rad"), ("joint_vel", n_q, "rad/s"), ("prev_action", n_a, "[-1, 1]"),
            ("palm_pos", 3, "m, table frame"), ("palm_quat", 4, "w x y z"),
            ("fingertips", 15, "m, table frame, thumb..little x xyz"),
            ("goal_label_onehot", NUM_LABELS, "0 none, 1..21 DexYCB ids")] + \
        [(t.name, t.width, t.unit) for t in env.task_obs["policy"]]


def policy_obs(env) -> torch.Tensor:
    n = env.robot_qpos.shape[0]
    parts = [env.robot_qpos, env.robot_qvel, env.prev_action, env.palm_pos, env.palm_quat,
             env.keypoints.reshape(n, -1),
             torch.nn.functional.one_hot(env.goal_label, NUM_LABELS).to(env.robot_qpos.dtype)]
    return torch.cat(parts + task_values(env, "policy"), dim=-1)


def cloud_obs(env) -> torch.Tensor:
    order = env.task.cloud_order[:, :, None, None].expand_as(env.object_clouds)
    return torch.gather(env.object_clouds, 1, order).reshape(env.num_envs, -1)


def critic_state(env) -> torch.Tensor:
    """[N, 2 + D]: episode time, lifted flag, then the task's and the stateful reward terms' memory."""
    t = env.task
    time = torch.log1p(env.episode_length_buf.float() / 10.0)[:, None]
    parts = [time, t.lifted.float()[:, None], t.critic_state()]
    parts += [term.critic_state() for _, term in env.rewards.stateful]
    parts += env.command_manager.critic_state()
    parts += [history.critic_state() for history in env.history_groups.values()]
    return torch.cat(parts, dim=-1)


def critic_obs(env) -> torch.Tensor:
    t = env.task
    per_obj = torch.cat([t.object_pos, t.object_quat, t.object_linvel, t.object_angvel], dim=-1)
    return torch.cat([per_obj.reshape(env.num_envs, -1), t.fingertip_dist, t.goal_pos]
                     + task_values(env, "critic") + [critic_state(env)], dim=-1)


def observation_sizes(env) -> dict[str, int]:
    o, p = env.object_clouds.shape[1:3]
    return {"policy": sum(w for _, w, _ in policy_layout(env)), "cloud": o * p * 3,
            "critic": 13 * o + 8 + sum(t.width for t in env.task_obs["critic"]) + critic_state(env).shape[1],
            **{name: h.observation().shape[1] for name, h in env.history_groups.items()}}


def compute_observations(env) -> TensorDict:
    obs = {"policy": policy_obs(env), "cloud": cloud_obs(env), "critic": critic_obs(env),
           **{name: h.observation() for name, h in env.history_groups.items()}}
    # a world that just went non-finite is reset before this, but never let a NaN reach the learner
    obs = {k: torch.nan_to_num(v, nan=0.0, posinf=0.0, neginf=0.0) for k, v in obs.items()}
    return TensorDict(obs, batch_size=[env.num_envs], device=env.device)
