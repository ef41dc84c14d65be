"""A deterministic policy rollout from a reset, recorded so it can be replayed, drawn and checked.

Used by the run's evaluation (:func:`runners.train.evaluate`, stored in ``run.mcap``), by
``python -m trackrl.play`` (``play.mcap``, ``play.mp4``) and by the training videos. Recorded per
step ``t`` (the state after the policy's ``t+1``-th action; a world whose episode ended at ``t`` is
recorded after its reset, as the env leaves it) for the first ``W`` worlds, numpy arrays:

    fingertips   [T, W, 5, 3]   the robot's mapped fingertips kʳ (table frame, m)
    prediction   [T, W, 5, 3]   Π_h's k̂ʰ for the same step (NaN without the Π_h command)
    clouds       [T, W, O, P, 3], object_mask [T, W, O]
    reward       [T, W], done [T, W] (the episode ended at this step)
    qpos         [T, W, nq]     the full MuJoCo state of positions (robot, objects, drawer)
    mocap_pos    [T, W, nmocap, 3], mocap_quat [T, W, nmocap, 4] (e.g. lift_throw's bin)
    object_pos   [T, W, O, 3], object_quat [T, W, O, 4]   the task's object poses (COM, w x y z)
    variant_geoms [G]           ids of the geoms whose shape differs per world (object slots)
    geom_dataid [T, W, G], geom_size / geom_pos [T, W, G, 3], geom_quat [T, W, G, 4]  their values
    rewarded     [5], dt []     rewarded fingertip slots; control period (s)

With these, :class:`envs.replay.HostReplay` poses a classic MuJoCo copy of the scene exactly as the
env had it (tests/test_play.py checks that the replayed fingertips match the recorded ones).
"""

from __future__ import annotations

import numpy as np
import torch
import warp as wp

from envs.replay import VARIANT_FIELDS
PER_STEP = ("fingertips", "prediction", "clouds", "object_mask", "reward", "done", "qpos", "mocap_pos",
            "mocap_quat", "object_pos", "object_quat", *VARIANT_FIELDS)


class Recorder:
    """Collects the per-step arrays above for the first ``worlds`` worlds of ``env``."""

    def __init__(self, env, pi_h=None, worlds: int = 1):
        self.env, self.pi_h = env, pi_h
        self.worlds = max(1, min(int(worlds), int(env.num_envs)))
        # object slots hold a per-world mesh (envs/tasks/scene.py); tasks without slots have none
        self.geoms = [int(g) for g in getattr(env.task, "geom_ids", [])]
        self.rows: dict[str, list] = {k: [] for k in PER_STEP}

    def record(self, reward: torch.Tensor, done: torch.Tensor) -> None:
        e, w = self.env, self.worlds
        # copies: on CPU .cpu().numpy() of a float32 view would alias the live warp buffer
        np_ = lambda x: np.array(x[:w].detach().float().cpu().numpy(), copy=True)
        rows = self.rows
        rows["fingertips"].append(np_(e.keypoints))
        pred = self.pi_h.prediction if self.pi_h is not None else e.keypoints * float("nan")
        rows["prediction"].append(np_(pred))
        rows["clouds"].append(np_(e.object_clouds))
        rows["object_mask"].append(np.array(e.object_mask[:w].cpu().numpy(), copy=True))
        rows["reward"].append(np_(reward))
        rows["done"].append(done[:w].cpu().numpy().astype(bool))
        rows["qpos"].append(np_(e.qpos))
        rows["mocap_pos"].append(np_(e.mocap_pos))
        rows["mocap_quat"].append(np_(wp.to_torch(e.d.mocap_quat)))
        rows["object_pos"].append(np_(e.task.object_pos))
        rows["object_quat"].append(np_(e.task.object_quat))
        for f in VARIANT_FIELDS:
            view = e.model_view(f)[:w, self.geoms]
            rows[f].append(np.array(view.cpu().numpy(), dtype=np.int32 if f == "geom_dataid" else np.float32))

    def __len__(self) -> int:
        return len(self.rows["qpos"])

    def arrays(self) -> dict[str, np.ndarray]:
        if not len(self):
            raise ValueError("Recorder.arrays: nothing recorded")
        out = {k: np.stack(v) for k, v in self.rows.items()}
        out["variant_geoms"] = np.asarray(self.geoms, np.int32)
        out["rewarded"] = torch.as_tensor(self.env.keypoint_rewarded).cpu().numpy()
        out["dt"] = np.asarray(float(self.env.control_dt), dtype=np.float64)
        return out

    def clear(self) -> None:
        for v in self.rows.values():
            v.clear()


@torch.inference_mode()
def rollout(policy, env, pi_h, steps: int, worlds: int, device, on_step=None) -> tuple[dict, dict]:
    """Reset every world, then ``steps`` deterministic steps of ``policy``; the recorded arrays of
    the first ``worlds`` worlds and a summary over all worlds. ``pi_h``: the env's Π_h command
    (:class:`envs.commands.PredictedKeypoints`) or None; ``on_step(recorder)`` after each step (the
    viewer of ``trackrl.play`` draws with it)."""
    obs = env.reset()[0].to(device)
    rec = Recorder(env, pi_h, worlds)
    rewards, successes = [], []
    for _ in range(steps):
        obs, rew, dones, extras = env.step(policy(obs).to(env.device))
        obs = obs.to(device)
        rec.record(rew, dones)
        rewards.append(float(rew.float().mean()))
        ended = int(dones.sum())
        if ended and "Episode/success" in extras.get("log", {}):   # mean over the episodes ended now
            successes += [float(extras["log"]["Episode/success"])] * ended
        if on_step is not None:
            on_step(rec)
    arrays = rec.arrays()
    err = None
    if pi_h is not None:
        rew_slots = arrays["rewarded"].astype(bool)
        err = float(np.linalg.norm(arrays["prediction"] - arrays["fingertips"], axis=-1)[..., rew_slots].mean() * 1000)
    summary = {"steps": int(steps), "worlds": int(env.num_envs), "from_reset": True,
               "mean_reward": float(np.mean(rewards)) if rewards else None,
               "success_rate": float(np.mean(successes)) if successes else None, "pred_err_mm": err}
    return arrays, summary
