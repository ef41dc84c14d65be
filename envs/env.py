"""TrackEnv: the four tasks x every robot as one batched mujoco-warp env implementing rsl-rl's VecEnv.

Stage boundary (what rsl-rl and the PPO stage use)::

    env = TrackEnv(cfg, commands={})   # cfg: conf/env.yaml's keys (or a config holding them, as the run's);
                                   #      commands: those reward.commands names (envs/commands.py); or make_env()
    obs = env.get_observations()   # TensorDict {policy [N,Dp], cloud [N,O*P*3], critic [N,Dc], + history groups}
    obs, rew, dones, extras = env.step(actions)   # actions [N, num_actions] in [-1, 1]
        rew [N] float, dones [N] bool (terminated | timed out | non-finite reset),
        extras["time_outs"] [N] bool (episode-length ends: bootstrapped by PPO),
        extras["log"] {str: scalar tensor} (success rate, the task's failure reasons, reward terms,
        commands' metrics); with history groups also "final_obs" and "nonfinite" (envs/observations.py).
    attributes: num_envs, num_actions, max_episode_length, episode_length_buf [N] long, device, cfg,
        keypoints [N,5,3] (the robot's fingertips in the human layout thumb..little), keypoint_rewarded
        [5] bool (keypoint_rewarded_ids: its indices), object_clouds [N,O,P,3], object_mask [N,O],
        goal_label [N] long, task (its state: envs/tasks/base.py), command_manager (envs/commands.py),
        on_reset(fn(env_ids)) to register per-world reset callbacks.
    An episode ends on the task's success, on one of its termination terms (its yaml's
    ``terminations``, logged as ``Episode/fail_<name>``), on a time-out or a non-finite world.

Observation groups: :mod:`envs.observations`. Rewards: :mod:`envs.rewards`. Terminations:
:mod:`envs.terminations`. Commands: :mod:`envs.commands`. Every term a config names is loaded and
checked by :mod:`envs.terms`.

Physics: ``sim.decimation`` mujoco-warp steps per control step and a kinematics pass (so body and
site poses are those of the new qpos), captured in one warp graph (``wp.ScopedCapture``; CPU and
CUDA alike). Torch sees mjwarp arrays zero-copy (``wp.to_torch``).
Contacts/constraints: ``sim.nconmax``/``sim.njmax`` per world. After every control step a world whose
state is non-finite or whose constraint rows (``nefc > njmax``) or contacts overflowed is reset and
counted in ``extras["log"]["Episode/nonfinite_resets"]``; it gets reward 0, and the observations
are NaN-scrubbed, so nothing non-finite reaches another world or the learner. Resets by mask write
only those worlds' rows (qpos/qvel/ctrl/mocap and per-world model fields).
"""

from __future__ import annotations

import warnings

import mujoco
import mujoco_warp as mjw
import torch
import warp as wp
from rsl_rl.env import VecEnv

from envs import observations, physics
from envs.commands import CommandManager
from envs.memory import check_physics_memory
from envs.pregrasp import PregraspStarts
from envs.rewards import RewardManager
from envs.robots import load_robot
from envs.tasks import scene
from envs.tasks.registry import make_task
from envs.terminations import Terminations
from trackrl_core.devices import resolve_device
from trackrl_core.errors import ConfigError
from trackrl_core.stage import compose, to_dict

PER_WORLD_FIELDS = scene.GEOM_FIELDS + scene.BODY_FIELDS + ("geom_friction",)


def make_env(overrides=(), config_name: str = "env") -> "TrackEnv":
    """Compose ``conf/<config_name>.yaml`` with Hydra overrides and build the env."""
    return TrackEnv(compose(config_name, overrides))


def _warp_device(device: str) -> str:
    """The warp device of the resolved ``device`` (:func:`trackrl_core.devices.resolve_device`): warp
    names GPUs by index and must see the GPU torch sees."""
    device = resolve_device(device)
    if device == "cpu":
        return device
    dev = device if ":" in device else "cuda:0"
    if int(dev.split(":")[1]) >= wp.get_cuda_device_count():
        raise ConfigError(f"device={device!r}: warp sees {wp.get_cuda_device_count()} CUDA device(s), "
                          f"torch {torch.cuda.device_count()}")
    return dev


class TrackEnv(VecEnv):
    def __init__(self, cfg, commands: dict | None = None):
        """``cfg``: the composed env config; ``commands``: {name: factory(env)} of the commands that
        ``reward.commands`` names (:mod:`envs.commands`)."""
        self.cfg = to_dict(cfg)
        c = self.cfg
        for key in ("task", "robot", "sim", "reward"):
            if key not in c:
                raise ConfigError(f"env config: missing group '{key}' (compose conf/env.yaml)")
        self.num_envs = int(c["num_envs"])
        if self.num_envs < 1:
            raise ConfigError(f"num_envs={self.num_envs}: need at least one world")
        wdev = _warp_device(c["device"])
        self.device = torch.device(wdev)
        self.wp_device = wp.get_device(wdev)
        sim = c["sim"]
        self.physics = physics.Physics.from_cfg(sim)
        self.decimation, self.sim_dt = self.physics.decimation, self.physics.dt
        self.control_dt = self.sim_dt * self.decimation
        self.max_episode_length = int(c["episode_length"])
        self.gen = torch.Generator(device=self.device)
        self.gen.manual_seed(int(c["seed"]))

        self.robot = load_robot(c["robot"])
        self.task = make_task(c["task"])
        self.spec = mujoco.MjSpec()
        with physics.using(self.physics):  # every geom of the scene takes this env's sim config
            physics.apply_options(self.spec)
            self.robot.attach_to(self.spec)
            self.task.build(self.spec)
        try:
            with warnings.catch_warnings():  # attach notes (timestep kept, empty prefix) are expected
                warnings.simplefilter("ignore", UserWarning)
                self.mj_model = self.spec.compile()
        except Exception as e:
            raise ConfigError(f"task={self.task.name} robot={self.robot.name}: scene does not compile: {e}") from None
        self._setup_sim(sim)
        self._bind_robot()
        self._callbacks = []
        self.task.bind(self)
        self.goal_label = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.object_mask = torch.ones(self.num_envs, self.task.num_objects, dtype=torch.bool, device=self.device)
        self.object_clouds = torch.zeros(self.num_envs, self.task.num_objects,
                                         self.task.cloud_local.shape[2], 3, device=self.device)
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        curriculum = c["task"].get("pregrasp") or {}   # optional, off in the paper presets (envs/pregrasp.py)
        self.pregrasp = PregraspStarts(self, curriculum) if float(curriculum.get("fraction", 0.0)) > 0 else None
        self.reset_all()
        # the task's own observation and termination terms (its yaml), checked on the reset state
        self.task_obs = observations.bind_task_terms(self, c["task"]["observations"])
        self.terminations = Terminations(self, c["task"]["terminations"])
        self._log = {k: torch.tensor(0.0, device=self.device) for k in
                     ["Episode/success", *self.terminations.log_keys, "Episode/fail_timeout", "Episode/length"]}
        # the reward preset's commands and history groups, then its terms (which may read both)
        self.command_manager = CommandManager(self, c["reward"].get("commands"), commands)
        self.history_groups = observations.bind_history_groups(self, c["reward"].get("observations"))
        self.rewards = RewardManager(self, c["reward"])
        self._log.update({f"Episode_Reward/{n}": torch.tensor(0.0, device=self.device)
                          for n in self.rewards.names})

    # ---------------------------------------------------------------- setup
    def _setup_sim(self, sim: dict) -> None:
        n, m = self.num_envs, self.mj_model
        self.nconmax, self.njmax = int(sim["nconmax"]), int(sim["njmax"])
        with wp.ScopedDevice(self.wp_device):
            host = mujoco.MjData(m)
            mujoco.mj_forward(m, host)
            # an impossible num_envs: refused with an estimate, not a MemoryError deep in warp
            check_physics_memory(m, host, self.wp_device, n, self.nconmax, self.njmax)
            self.m = mjw.put_model(m, batch_sizes={f: n for f in PER_WORLD_FIELDS})
            self.m.opt.warn_overflow = 0  # overflow is detected per world and reset (see docstring)
            self.d = mjw.put_data(m, host, nworld=n, nconmax=self.nconmax, njmax=self.njmax)
            self._reset_mask = wp.zeros(n, dtype=bool)
            mjw.step(self.m, self.d)  # compile kernels outside the capture
            mjw.fwd_kinematics(self.m, self.d)
            mjw.reset_data(self.m, self.d, reset=self._reset_mask)
            # reset_data re-defines its kernels on every call (~20 ms of Python on CPU): capture it
            # (its mask array is fixed) and the kinematics, like the physics, into warp graphs
            self.graph = self.reset_graph = self.kin_graph = None
            if bool(sim["capture"]):
                with wp.ScopedCapture() as cap:
                    self._physics()
                self.graph = cap.graph
                with wp.ScopedCapture() as cap:
                    mjw.reset_data(self.m, self.d, reset=self._reset_mask)
                self.reset_graph = cap.graph
                with wp.ScopedCapture() as cap:
                    mjw.fwd_kinematics(self.m, self.d)
                self.kin_graph = cap.graph
        t = wp.to_torch
        d = self.d
        self.qpos, self.qvel, self.ctrl = t(d.qpos), t(d.qvel), t(d.ctrl)
        self.qacc_warmstart, self.mocap_pos = t(d.qacc_warmstart), t(d.mocap_pos)
        self.xpos, self.xquat, self.xipos = t(d.xpos), t(d.xquat), t(d.xipos)
        self.xmat, self.geom_xpos, self.site_xpos = t(d.xmat), t(d.geom_xpos), t(d.site_xpos)
        self._nefc, self._nacon = t(d.nefc), t(d.nacon)
        self._con_world = t(d.contact.worldid)
        self._con_slot = torch.arange(self._con_world.shape[0], device=self.device)   # the contact pool's slots
        self._reset_mask_t = t(self._reset_mask)

    def _launch(self, graph, fallback) -> None:
        with wp.ScopedDevice(self.wp_device):
            if graph is not None:
                wp.capture_launch(graph)
            else:
                fallback()

    def _physics(self) -> None:
        for _ in range(self.decimation):
            mjw.step(self.m, self.d)
        # mjw.step computes kinematics before it integrates, so after it xpos/site_xpos describe the
        # state one substep back; refresh them so keypoints, palm and object poses match qpos
        # (a recorded qpos then replays to the recorded fingertips). The dynamics are unchanged: the
        # next step recomputes kinematics first anyway.
        mjw.fwd_kinematics(self.m, self.d)

    def _bind_robot(self) -> None:
        r, m, dev = self.robot, self.mj_model, self.device
        ids = lambda names, fn: torch.tensor([fn(n) for n in names], dtype=torch.long, device=dev)
        joints = r.arm_joints + r.hand_joints
        self.robot_qadr = ids(joints, lambda n: m.joint(n).qposadr[0])
        self.robot_vadr = ids(joints, lambda n: m.joint(n).dofadr[0])
        self.n_arm_joints = len(r.arm_joints)
        self.act_ids = ids(r.actuators, lambda n: m.actuator(n).id)
        self.num_actions = r.num_actions
        self.n_arm = len(r.arm_actuators)
        self.palm_id = m.body(r.palm_body).id
        self.site_ids = ids(r.keypoint_sites, lambda n: m.site(n).id)
        self.kp_weights = torch.as_tensor(r.keypoint_matrix(), dtype=torch.float32, device=dev)
        self.keypoint_rewarded = torch.tensor(r.rewarded, dtype=torch.bool, device=dev)
        self.keypoint_rewarded_ids = self.keypoint_rewarded.nonzero().flatten()   # a bool mask index syncs
        self.home_qpos = torch.as_tensor(m.qpos0, dtype=torch.float32, device=dev).clone()
        for j, v in r.home_qpos.items():
            self.home_qpos[m.joint(j).qposadr[0]] = v
        self.home_ctrl = torch.as_tensor(r.home_ctrl(), dtype=torch.float32, device=dev)
        self.ctrl_low = torch.as_tensor(r.ctrl_range[:, 0], dtype=torch.float32, device=dev)
        self.ctrl_high = torch.as_tensor(r.ctrl_range[:, 1], dtype=torch.float32, device=dev)
        self.arm_target = self.home_ctrl[: self.n_arm].repeat(self.num_envs, 1)
        self.prev_action = torch.zeros(self.num_envs, self.num_actions, device=dev)
        # randomisation is opt-in per kind: an absent one is none (noise 0, scale 1), not a default
        # shadowing the yaml (cabinet randomises the arm only)
        dr = self.cfg["task"].get("randomize") or {}
        # arm reset noise: ``arm_noise`` rad on every joint, plus ``arm_noise_range`` x each joint's
        # range drawn as IsaacGymEnvs' AllegroKuka does (default + frac * U[lower - default, upper -
        # default]): worlds that start apart keep one critic slope from moving them all one way
        arm = [m.joint(j) for j in r.arm_joints]
        lower = torch.tensor([float(j.range[0]) for j in arm], device=dev)
        upper = torch.tensor([float(j.range[1]) for j in arm], device=dev)
        home = self.home_qpos[self.robot_qadr[: self.n_arm_joints]]
        limited = torch.tensor([bool(m.jnt_limited[j.id]) for j in arm], device=dev)
        self.arm_noise_low = torch.where(limited, lower - home, torch.zeros_like(home))
        self.arm_noise_high = torch.where(limited, upper - home, torch.zeros_like(home))
        self.dr = {"arm_noise": float(dr.get("arm_noise", 0.0)), "arm_noise_range": float(dr.get("arm_noise_range", 0.0)),
                   "friction": tuple(dr.get("friction_scale", (1.0, 1.0))),
                   "mass": tuple(dr.get("mass_scale", (1.0, 1.0)))}

    # ------------------------------------------------ per-world model access
    def model_view(self, field: str) -> torch.Tensor:
        """Zero-copy torch view of a per-world model field ([N, ...])."""
        return wp.to_torch(getattr(self.m, field))

    def variant_table(self, assets, num_slots, collision):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            return scene.variant_table(self.spec, assets, num_slots, collision)

    # ------------------------------------------------------------- derived
    @property
    def robot_qpos(self):
        return self.qpos[:, self.robot_qadr]

    @property
    def robot_qvel(self):
        return self.qvel[:, self.robot_vadr]

    @property
    def palm_pos(self):
        return self.xpos[:, self.palm_id]

    @property
    def palm_quat(self):
        return self.xquat[:, self.palm_id]

    def joint_speed(self, part: str) -> torch.Tensor:
        v = self.robot_qvel
        if part == "arm":
            return v[:, : self.n_arm_joints]
        if part == "hand":
            return v[:, self.n_arm_joints:]
        raise ConfigError(f"joint_speed: part must be 'arm' or 'hand', got {part!r}")

    def _update_keypoints(self) -> None:
        self.keypoints = torch.einsum("ks,nsc->nkc", self.kp_weights, self.site_xpos[:, self.site_ids])

    # --------------------------------------------------------------- reset
    def on_reset(self, fn) -> None:
        """Register ``fn(env_ids)``: called after worlds ``env_ids`` reset (stateful terms, predictor)."""
        self._callbacks.append(fn)

    def reset_all(self) -> None:
        self._reset(torch.arange(self.num_envs, device=self.device))

    def resume_state(self) -> dict:
        """What a checkpoint keeps: the reset generator before the latest reset and the pre-grasp
        curriculum's average. Not the worlds (Π_h's KV cache alone is GBs at 16k): a resumed run
        restarts them from a reset, drawn as the latest reset drew its worlds."""
        return {"gen": self._gen_before_reset, "pregrasp_success_home":
                None if self.pregrasp is None else self.pregrasp.success_home}

    def restore_resume_state(self, state: dict) -> None:
        """Restore ``resume_state()`` (mapped to any device); the caller then calls ``reset_all``: a run
        checkpointed when all its worlds had just reset continues as if uninterrupted."""
        self.gen.set_state(state["gen"].to("cpu", torch.uint8))   # generator states are CPU byte tensors
        if self.pregrasp is not None and state.get("pregrasp_success_home") is not None:
            self.pregrasp.success_home = float(state["pregrasp_success_home"])

    def reset(self):  # rsl-rl compatibility: full reset, returns observations
        self.reset_all()
        return self.get_observations(), {}

    def _reset(self, ids: torch.Tensor) -> None:
        if len(ids) == 0:
            return
        self._gen_before_reset = self.gen.get_state()   # host-side (seed, offset) on CUDA: no sync
        self._reset_mask_t.zero_()
        self._reset_mask_t[ids] = True
        self._launch(self.reset_graph, lambda: mjw.reset_data(self.m, self.d, reset=self._reset_mask))
        q = self.home_qpos.repeat(len(ids), 1)
        noise = self.dr["arm_noise"] * (2 * torch.rand(len(ids), self.n_arm_joints, generator=self.gen,
                                                        device=self.device) - 1)
        if self.dr["arm_noise_range"] > 0:
            u = torch.rand(len(ids), self.n_arm_joints, generator=self.gen, device=self.device)
            noise = noise + self.dr["arm_noise_range"] * (self.arm_noise_low + (self.arm_noise_high - self.arm_noise_low) * u)
        q[:, self.robot_qadr[: self.n_arm_joints]] += noise
        self.qpos[ids] = q
        ctrl = self.home_ctrl.repeat(len(ids), 1)
        ctrl[:, : self.n_arm] = torch.clamp(ctrl[:, : self.n_arm] + noise[:, : self.n_arm],
                                            self.ctrl_low[: self.n_arm], self.ctrl_high[: self.n_arm])
        self.ctrl[ids[:, None], self.act_ids] = ctrl
        self.arm_target[ids] = ctrl[:, : self.n_arm]
        self.prev_action[ids] = 0.0
        self.episode_length_buf[ids] = 0
        self.task.reset(self, ids)
        if self.pregrasp is not None:
            self.pregrasp.apply(self, ids)
        # kinematics is a function of qpos only: other worlds' state is unchanged
        self._launch(self.kin_graph, lambda: mjw.fwd_kinematics(self.m, self.d))
        self._update_keypoints()
        self.task.after_reset(self, ids)
        if hasattr(self, "rewards"):
            self._log.update(self.rewards.reset(ids))
            self.command_manager.reset(ids)
            for history in self.history_groups.values():
                history.reset(ids)
        for fn in self._callbacks:
            fn(ids)

    # ---------------------------------------------------------------- step
    def get_observations(self):
        return observations.compute_observations(self)

    def step(self, actions: torch.Tensor):
        self.command_manager.prefetch()   # a command's work for this step may overlap the physics
        a = torch.nan_to_num(actions.to(self.device, torch.float32), 0.0).clamp(-1.0, 1.0)
        ctrl = self.robot.action_to_ctrl(a, self.arm_target, dt=self.control_dt)
        self.arm_target = ctrl[:, : self.n_arm]
        self.ctrl[:, self.act_ids] = ctrl
        self._launch(self.graph, self._physics)
        self.prev_action = a
        self.episode_length_buf += 1
        bad = self._bad_worlds()
        self._update_keypoints()
        self.task.update(self)
        for history in self.history_groups.values():
            history.push()
        rew = self.rewards.compute(~bad)
        self.command_manager.step()       # after the reward, before the resets (envs/commands.py)
        final_obs = {name: h.observation() for name, h in self.history_groups.items()}
        time_out = self.episode_length_buf >= self.max_episode_length
        failed = self.terminations.compute()
        terminated = self.task.success | failed.any(0) | bad
        dones = terminated | time_out
        ids = dones.nonzero(as_tuple=False).flatten()
        # Episode/* outcome keys only on steps where episodes ended: rsl-rl's logger averages each
        # key over the steps that carry it, so a stale value repeated on other steps would bias it.
        log = {"Episode/nonfinite_resets": bad.sum().float(), **self._step_metrics()}
        ended = len(ids) > 0
        if ended:
            self._episode_log(ids, failed, time_out & ~terminated)
        self._reset(ids)  # also fills the ended episodes' Episode_Reward/* sums into self._log
        if ended:
            log.update(self._log)
        log.update(self.command_manager.log)
        extras = {"time_outs": time_out & ~terminated, "log": log}
        if final_obs:   # the history groups before this step's resets (envs/observations.py)
            extras["final_obs"], extras["nonfinite"] = final_obs, bad
        return self.get_observations(), rew, dones, extras

    def _step_metrics(self) -> dict[str, torch.Tensor]:
        """Per-step means over all worlds (``Metrics/*``): what a learning curve shows before any
        episode succeeds — how close the hand gets (closest rewarded fingertip to the target, m)."""
        t = self.task
        closest = t.fingertip_dist.index_select(1, self.keypoint_rewarded_ids).min(dim=-1).values   # no mask sync
        return {"Metrics/closest_fingertip_m": closest.mean(), "Metrics/lifted": t.lifted.float().mean()}

    def _bad_worlds(self) -> torch.Tensor:
        finite = torch.isfinite(self.qpos).all(1) & torch.isfinite(self.qvel).all(1)
        over = self._nefc > self.njmax
        # contacts share one pool of nconmax*N: on overflow, blame the worlds over their share
        used = (self._con_slot < self._nacon[0]).float()
        counts = torch.zeros(self.num_envs, device=self.device).scatter_add_(
            0, self._con_world.long().clamp(0, self.num_envs - 1), used)
        over |= (self._nacon[0] > self._con_world.shape[0]) & (counts >= self.nconmax)
        return ~finite | over

    def _episode_log(self, ids, failed, time_out) -> None:
        t = self.task
        self._log["Episode/success"] = t.success[ids].float().mean()
        self._log.update(self.terminations.episode_log(failed, ids))
        self._log["Episode/fail_timeout"] = time_out[ids].float().mean()
        self._log["Episode/length"] = self.episode_length_buf[ids].float().mean()
        if self.pregrasp is not None:
            self._log.pop("Episode/success_home", None)   # only when home starts ended this step
            self._log.update(self.pregrasp.episodes_ended(ids, t.success))
