"""The paper's tracking reward r_track as an env reward term (Eq. 2 of the paper).

    r_track(t+1) = -scale * || k̂ʰ_{t+1} - kʳ_{t+1} ||²        (paper; ``norm: l2sq``)
    r_track(t+1) = -scale * mean | k̂ʰ_{t+1} - kʳ_{t+1} |        (released code; ``norm: l1mean``)

kʳ_{t+1} is ``env.keypoints`` after the step (the robot's fingertips mapped to the human layout); only
the slots of ``env.keypoint_rewarded`` count (the Allegro's synthetic "ring" slot is input only).
k̂ʰ_{t+1} = Π_h(robot keypoint history up to t, object clouds up to t, goal label) comes from the
stage-2 predictor, decoded incrementally (one token per control step, per-world KV cache).

Time indexing (why the term keeps a copy of the previous state). The reward of the step t -> t+1 is
computed after the physics step, when the env already holds state t+1. At that moment the term

1. appends the state of time t (kept from the previous call: keypoints, clouds, mask, label) to
   each world's history and asks Π_h for the next keypoints -> k̂ʰ_{t+1};
2. compares k̂ʰ_{t+1} with env.keypoints = kʳ_{t+1} -> r_track;
3. keeps state t+1 for the next call.

A world's history starts fresh at its reset: the env's reward manager calls the term's
``reset(env_ids)`` from the env's reset, after the new state (qpos, keypoints, clouds, goal label) is
written (``envs/env.py``: ``TrackEnv._reset``); it clears those worlds' KV cache and overwrites the
kept state with the *reset* state s_0. So the first step after a reset is rewarded against Π_h(k_0)
— a prediction from a one-step history holding only the new episode, never the previous one.
(``reset`` is also a valid ``env.on_reset`` callback for an env whose manager does not call it.)

Non-finite worlds (the env resets them the same step and zeroes their reward) would put NaN into
their KV cache, where masked-out slots still enter the attention product as 0·NaN: the kept state is
NaN-scrubbed before it is fed to Π_h.

Speed (``speed`` config group, measured by ``benchmarks/e2e_speed.py``): ``cuda_graph`` replays the
decode step from a CUDA graph (:class:`~trackrl.predictor.incremental.IncrementalPredictor`; eager
on CPU); ``prefetch`` starts the prediction for t+1 on a side CUDA stream when
:meth:`TrackingReward.prefetch` is called — by ``InstrumentedEnv.step`` just before ``env.step`` —
so that it overlaps the physics of that step; the call after the physics waits for it. Between the
two nothing can touch the term's state (resets come after the reward), and a term that was not
prefetched computes the prediction in the call as before. On CPU ``prefetch`` computes it at once.
The kept state lives in fixed buffers (written in place) that the graph and the side stream read.
``check_labels`` re-checks the goal labels against the vocabulary every step (a host sync); off by
default, since :func:`check_predictor_fits` proved the env's label vocabulary equals the predictor's.

The critic sees what r_track will be measured against (:meth:`TrackingReward.critic_state`, called
by the env's critic observation after the step's resets): k̂ʰ_{t+1} − kʳ_t over the rewarded slots.
That prediction is computed then, from the kept state t, and kept as the pending prediction that
the next call uses — one decode step per control step either way (the decoder's KV cache advances
once per call of ``inc.step``, so the prediction is never computed twice for one step). So inside
the env's step loop the prediction is always pending by the time ``prefetch`` is called, and
``prefetch`` only still starts one for an env whose observations were not built after its last
step (it is kept for that; it no longer overlaps the physics in training).

Each call also fills ``self.log`` (``extras["log"]`` keys): the r_track mean and the prediction error
in mm (mean Euclidean distance over rewarded fingertips). With ``profile=True`` the predictor call is
timed with CUDA-synchronised timers (``predict_seconds``, summed over calls).
"""

from __future__ import annotations

import time
from pathlib import Path

import torch

from trackrl.core.errors import ArtifactError, ConfigError, TrackrlError

NORMS = ("l2sq", "l1mean")
TRACK_FUNC = "runners.tracking:TrackingReward"   # the term's ``func`` in conf/reward/ours.yaml


def tracking_error(prediction: torch.Tensor, keypoints: torch.Tensor, rewarded: torch.Tensor,
                   norm: str) -> torch.Tensor:
    """Per-world distance [N] between predicted and robot keypoints [N, K, 3] over the rewarded slots
    (``rewarded``: a [K] bool mask, or the slots' indices — no host sync on a GPU)."""
    diff = (prediction - keypoints)[:, rewarded]                       # [N, R, 3]
    if norm == "l2sq":
        return diff.square().sum(dim=(1, 2))
    if norm == "l1mean":
        return diff.abs().mean(dim=(1, 2))
    raise ConfigError(f"reward track.params.norm: unknown norm '{norm}', expected one of {NORMS}")


def check_predictor_fits(meta: dict, env, where: str) -> None:
    """Refuse a predictor trained for another label vocabulary, cloud size or object count.

    ``meta`` is the predictor's ``meta`` (:attr:`trackrl.predictor.Predictor.meta`: ``vocab``,
    ``num_points``, ``max_objects``, ...).
    """
    from trackrl.core.objects import NUM_LABELS

    vocab = NUM_LABELS
    if int(meta["vocab"]) != vocab:
        raise ArtifactError(f"{where}: predictor label vocabulary has {meta['vocab']} labels, the task "
                            f"uses {vocab} (0 = none, DexYCB object ids); retrain stage 2")
    top = int(env.goal_label.max().item()) if env.goal_label.numel() else 0
    if top >= int(meta["vocab"]):
        raise ArtifactError(f"{where}: env goal label {top} is outside the predictor's vocabulary "
                            f"0..{int(meta['vocab']) - 1}")
    if int(meta["num_points"]) != int(env.object_clouds.shape[2]):
        raise ArtifactError(f"{where}: predictor takes {meta['num_points']} points per object cloud, the "
                            f"env gives {env.object_clouds.shape[2]}")
    if int(env.object_clouds.shape[1]) > int(meta["max_objects"]):
        raise ArtifactError(f"{where}: env has {env.object_clouds.shape[1]} objects, the predictor was "
                            f"trained for at most {meta['max_objects']}")


class TrackingReward:
    """Reward-manager term ``{func: runners.tracking:TrackingReward, weight, params}``.

    params (conf/reward/ours.yaml): ``norm``, ``scale``, ``dtype`` (predictor compute dtype; ``auto``:
    bfloat16 on CUDA, float32 on CPU), ``artifact`` (a predictor MCAP to load when no ``predictor`` is
    given). The runner gives, through the env's ``term_args`` (:func:`runners.train.tracking_args`):
    ``predictor`` (Π_h, loaded once), ``artifact`` (its path), ``profile``, and ``cuda_graph``,
    ``prefetch``, ``check_labels`` from the ``speed`` group.
    """

    def __init__(self, env, artifact: str | None = None, norm: str = "l2sq", scale: float = 1.0,
                 dtype: str = "auto", profile: bool = False, cuda_graph: bool = False, prefetch: bool = False,
                 check_labels: bool = False, predictor=None) -> None:
        from trackrl.predictor import IncrementalPredictor

        if norm not in NORMS:
            raise ConfigError(f"reward track.params.norm: unknown norm '{norm}', expected one of {NORMS}")
        if predictor is None:
            if not artifact:
                raise ConfigError("reward track.params.artifact: no predictor given (the runner loads Π_h "
                                  "from the source/preprocess/predictor config groups and hands it over)")
            from trackrl.core.artifacts import Artifact
            from trackrl.predictor import load_predictor

            predictor = load_predictor(Artifact(Path(artifact)) if isinstance(artifact, (str, Path))
                                       else artifact, env.device)
        check_predictor_fits(predictor.meta, env, f"predictor {artifact}")
        self.env = env
        self.norm, self.scale, self.profile = norm, float(scale), bool(profile)
        self.device = torch.device(env.device)
        if dtype == "auto":  # bf16 weights/activations where they pay (CUDA); outputs stay float32
            dtype = "bfloat16" if self.device.type == "cuda" else "float32"
        if dtype not in ("float32", "bfloat16", "float16"):
            raise ConfigError(f"reward track.params.dtype={dtype!r}; expected auto, float32, bfloat16 or float16")
        # stream only the env's object slots (same function as padding to max_objects, fewer tokens)
        self.inc = IncrementalPredictor(predictor, env.num_envs, self.device, getattr(torch, dtype),
                                        num_objects=int(env.object_clouds.shape[1]), check_labels=check_labels,
                                        cuda_graph=cuda_graph)
        self.rewarded = torch.as_tensor(env.keypoint_rewarded, dtype=torch.bool, device=self.device)
        self._rewarded_ids = self.rewarded.nonzero().flatten()   # indexing by a bool mask syncs every step
        self.prefetching = bool(prefetch)
        self._stream = torch.cuda.Stream(self.device) if self.prefetching and self.device.type == "cuda" else None
        self._pending: torch.Tensor | None = None     # a prefetched k̂ʰ_{t+1} not yet used
        self._keypoints = torch.zeros_like(env.keypoints)
        self._clouds = torch.zeros_like(env.object_clouds)
        self._mask, self._label = env.object_mask.clone(), env.goal_label.clone()
        self._keep_state(slice(None))
        self.inc.reset(torch.arange(env.num_envs, device=self.device))
        self.prediction = env.keypoints.clone()   # last k̂ʰ (for visualisation)
        self.predict_seconds, self.calls = 0.0, 0
        self.log: dict[str, torch.Tensor] = {}

    def _keep_state(self, ids) -> None:
        """Keep the env's current state (time t) as the next history token of worlds ``ids``."""
        env = self.env
        if isinstance(ids, slice):   # in place: a CUDA graph / the side stream reads these buffers
            torch.nan_to_num(env.keypoints, 0.0, 0.0, 0.0, out=self._keypoints)
            torch.nan_to_num(env.object_clouds, 0.0, 0.0, 0.0, out=self._clouds)
            self._mask.copy_(env.object_mask)
            self._label.copy_(env.goal_label)
        else:
            self._keypoints[ids] = torch.nan_to_num(env.keypoints[ids], 0.0, 0.0, 0.0)
            self._clouds[ids] = torch.nan_to_num(env.object_clouds[ids], 0.0, 0.0, 0.0)
            self._mask[ids] = env.object_mask[ids]
            self._label[ids] = env.goal_label[ids]

    def reset(self, env_ids: torch.Tensor) -> None:
        """Start the history of ``env_ids`` afresh from their (already written) reset state."""
        env_ids = torch.as_tensor(env_ids, device=self.device, dtype=torch.long)
        if env_ids.numel() == 0:
            return
        if self._pending is not None:
            # only after an error inside env.step: the prefetched step already consumed every world's
            # token; exact for a full reset (a cleared history), not for some worlds
            self._take_pending()
            if env_ids.numel() != self.env.num_envs:
                raise TrackrlError("TrackingReward.reset of some worlds while a prefetched Π_h prediction "
                                   "is pending (computed for the critic or prefetched: reset worlds inside env.step, after its reward)")
        self.inc.reset(env_ids)
        self._keep_state(env_ids)

    def _predict(self) -> torch.Tensor:
        if not self.profile:
            return self.inc.step(self._keypoints, self._clouds, self._mask, self._label)
        cuda = self.device.type == "cuda"
        if cuda:
            torch.cuda.synchronize(self.device)
        start = time.perf_counter()
        out = self.inc.step(self._keypoints, self._clouds, self._mask, self._label)
        if cuda:
            torch.cuda.synchronize(self.device)
        self.predict_seconds += time.perf_counter() - start
        return out

    def prefetch(self) -> None:
        """Start the prediction of the next call now (``prefetch`` on; see the module docstring)."""
        if not self.prefetching or self._pending is not None:
            return
        if self._stream is None:
            self._pending = self._predict()
            return
        self._stream.wait_stream(torch.cuda.current_stream(self.device))   # the kept state is written
        with torch.cuda.stream(self._stream):
            self._pending = self._predict()

    def critic_state(self) -> torch.Tensor:
        """[N, 3 R]: k̂ʰ_{t+1} − kʳ_t over the R rewarded slots (m) — the target of the next step's
        r_track, seen by the critic (computed now if not prefetched; the next call uses it)."""
        if self._pending is None:
            self._pending = self._predict()
        if self._stream is not None:   # prefetched on the side stream: wait for it here
            torch.cuda.current_stream(self.device).wait_stream(self._stream)
        delta = self._pending.to(self.env.keypoints.dtype) - self.env.keypoints
        return delta[:, self._rewarded_ids].reshape(self.env.num_envs, -1)

    def _take_pending(self) -> torch.Tensor | None:
        out, self._pending = self._pending, None
        if out is not None and self._stream is not None:
            main = torch.cuda.current_stream(self.device)
            main.wait_stream(self._stream)
            out.record_stream(main)   # allocated on the side stream, used (and freed) on this one
        return out

    def __call__(self, env) -> torch.Tensor:
        prediction = self._take_pending()
        if prediction is None:
            prediction = self._predict()
        prediction = prediction.to(env.keypoints.dtype)            # k̂ʰ_{t+1} from history ending at t
        robot = env.keypoints                                        # kʳ_{t+1}
        reward = -self.scale * tracking_error(prediction, robot, self._rewarded_ids, self.norm)
        err_mm = (prediction - robot)[:, self._rewarded_ids].norm(dim=-1).mean(dim=-1) * 1000.0
        self.prediction = prediction
        self._keep_state(slice(None))                                # state t+1 for the next call
        self.calls += 1
        self.log = {"/track/r_track": reward.mean(), "/track/pred_err_mm": err_mm.mean()}
        return reward
