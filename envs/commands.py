"""Commands: per-world targets the env computes every step for its reward terms (mjlab's command terms).

A reward preset names the commands it needs (``reward.commands``, e.g. reward=ours: ``pi_h``), and the
code that builds the env hands each one over (``runners/stage3.py``)::

    env = TrackEnv(cfg, commands={"pi_h": functools.partial(PredictedKeypoints, decoder=inc, ...)})
    env.command_manager.get_command("pi_h")   # [N, 5, 3] k̂ʰ_{t+1}: the target of this step's reward
    env.command_manager.get_term("pi_h")      # the PredictedKeypoints (prediction, log, critic_state)

A handed command is a factory ``f(env) -> term``; a term has ``command`` (the tensor), ``reset(env_ids)``
(from the env's reset, after the new state is written), ``prefetch()`` (at the start of ``env.step``),
``step()`` (after the step's reward, before its resets), ``critic_state()`` (appended to the critic's
observation, :func:`envs.observations.critic_state`) and ``log`` (merged into ``extras["log"]``).

:class:`PredictedKeypoints` — Π_h's prediction of the next fingertips, from the incremental decoder of
the stage-2 predictor (``predictor.FusedDecoder``, or ``predictor.IncrementalPredictor`` with
``speed.pi_h_decoder=ring``; built by the stage-3 assembly and duck-typed here: ``meta``, ``num_envs``, ``reset(env_ids)``, ``step(keypoints, clouds, object_mask,
label) -> [N, 5, 3]``, one token per control step, per-world KV cache).

Time indexing (why the command keeps a copy of the previous state). The reward of the step t -> t+1 is
computed after the physics step, when the env already holds state t+1; it compares the prediction
k̂ʰ_{t+1} = Π_h(robot keypoint history ≤ t, object clouds ≤ t, goal label) with kʳ_{t+1} =
``env.keypoints``. So the command

1. keeps the state of time t (keypoints, clouds, mask, label) as the next history token;
2. decodes k̂ʰ_{t+1} from it when it is first asked for (``command``: by the critic's observation after
   the previous step, a prefetch, or this step's reward) and keeps it as the *pending* prediction;
3. after the reward (``step``): records k̂ʰ_{t+1} as ``prediction``, logs its error against kʳ_{t+1},
   and keeps state t+1 for the next step.

One decode step per control step, whoever asks first (the decoder's KV cache advances once per call
of ``decoder.step``, so the prediction is never computed twice for one step, and ``step`` decodes it
if nobody asked). A world's history starts fresh at its reset: ``reset(env_ids)`` clears those worlds'
KV cache and overwrites the kept state with the *reset* state s_0. So the first step after a reset is
rewarded against Π_h(k_0) — a prediction from a one-step history holding only the new episode.

Non-finite worlds (the env resets them the same step and zeroes their reward) would put NaN into
their KV cache, where masked-out slots still enter the attention product as 0·NaN: the kept state is
NaN-scrubbed before it is fed to Π_h.

The critic sees what r_track will be measured against (:meth:`PredictedKeypoints.critic_state`,
called by the critic's observation after the step's resets): k̂ʰ_{t+1} − kʳ_t over the rewarded slots,
which makes it the pending prediction. So inside the env's step loop the prediction is always pending
by the time ``prefetch`` is called, and ``prefetch`` only still starts one for an env whose
observations were not built after its last step (it no longer overlaps the physics in training).

Speed (``speed`` config group, measured by ``benchmarks/e2e_speed.py``): the decoder's own
``cuda_graph`` (``speed.pi_h_graph``, on CUDA by default), attention and compile (``speed.pi_h_attention``,
``speed.pi_h_compile``) and ``check_labels`` (``speed.per_step_checks``); here
``prefetch`` (``speed.pi_h_prefetch``) starts the prediction on a side CUDA stream at the start of
``env.step``, so that it overlaps the physics (on CPU it computes it at once). Between the prefetch and
the reward nothing can touch the kept state (resets come after the reward). The kept state lives in
fixed buffers (written in place) that a CUDA graph and the side stream read. ``profile`` times the
decode with CUDA-synchronised timers (``predict_seconds``, summed over calls).

``log`` (``extras["log"]``): ``/track/pred_err_mm``, the prediction error of the step in mm (mean
Euclidean distance over the rewarded fingertips, before the step's resets).
"""

from __future__ import annotations

import time

import torch

from trackrl_core.errors import ArtifactError, ConfigError, TrackrlError
from trackrl_core.objects import NUM_LABELS


def check_predictor_fits(meta: dict, env, where: str) -> None:
    """Refuse a predictor trained for another label vocabulary, cloud size or object count.

    ``meta`` is the predictor's ``meta`` (``vocab``, ``num_points``, ``max_objects``, ...).
    """
    if int(meta["vocab"]) != NUM_LABELS:
        raise ArtifactError(f"{where}: predictor label vocabulary has {meta['vocab']} labels, the task "
                            f"uses {NUM_LABELS} (0 = none, DexYCB object ids); retrain stage 2")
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


class PredictedKeypoints:
    """Command ``pi_h``: k̂ʰ_{t+1} [N, 5, 3], Π_h's next fingertips (see the module docstring).

    ``decoder``: the incremental Π_h decoder for ``env.num_envs`` worlds; ``source``: where it came
    from (its artifact's path), named in errors; ``prefetch``, ``profile``: the speed switches above.
    """

    def __init__(self, env, decoder, source: str = "reward.commands.pi_h", prefetch: bool = False,
                 profile: bool = False) -> None:
        if int(decoder.num_envs) != int(env.num_envs):
            raise ConfigError(f"{source}: the Π_h decoder streams {decoder.num_envs} worlds, the env has "
                              f"{env.num_envs}")
        check_predictor_fits(decoder.meta, env, f"predictor {source}")
        self.env, self.decoder, self.profile = env, decoder, bool(profile)
        self.device = torch.device(env.device)
        self.rewarded_ids = env.keypoint_rewarded_ids
        self.prefetching = bool(prefetch)
        self._stream = torch.cuda.Stream(self.device) if self.prefetching and self.device.type == "cuda" else None
        self._pending: torch.Tensor | None = None     # k̂ʰ_{t+1}, decoded and not yet closed by step()
        self._keypoints = torch.zeros_like(env.keypoints)
        self._clouds = torch.zeros_like(env.object_clouds)
        self._mask, self._label = env.object_mask.clone(), env.goal_label.clone()
        self._keep_state(slice(None))
        decoder.reset(torch.arange(env.num_envs, device=self.device))
        self.prediction = env.keypoints.clone()   # k̂ʰ of the last step (for visualisation)
        self.predict_seconds, self.steps = 0.0, 0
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
            # a reset between steps (env.reset()) after the critic's observation decoded k̂ʰ_{t+1}: that
            # token is consumed; exact for a full reset (a cleared history), not for some worlds
            self._take_pending()
            if env_ids.numel() != self.env.num_envs:
                raise TrackrlError("PredictedKeypoints.reset of some worlds while a Π_h prediction is pending "
                                   "(computed for the critic or prefetched: reset worlds inside env.step, after its reward)")
        self.decoder.reset(env_ids)
        self._keep_state(env_ids)

    def _predict(self) -> torch.Tensor:
        if not self.profile:
            return self.decoder.step(self._keypoints, self._clouds, self._mask, self._label)
        cuda = self.device.type == "cuda"
        if cuda:
            torch.cuda.synchronize(self.device)
        start = time.perf_counter()
        out = self.decoder.step(self._keypoints, self._clouds, self._mask, self._label)
        if cuda:
            torch.cuda.synchronize(self.device)
        self.predict_seconds += time.perf_counter() - start
        return out

    def prefetch(self) -> None:
        """Start the decode of the next step's prediction now (``prefetch`` on; see the module docstring)."""
        if not self.prefetching or self._pending is not None:
            return
        if self._stream is None:
            self._pending = self._predict()
            return
        self._stream.wait_stream(torch.cuda.current_stream(self.device))   # the kept state is written
        with torch.cuda.stream(self._stream):
            self._pending = self._predict()

    @property
    def command(self) -> torch.Tensor:
        """k̂ʰ_{t+1} [N, 5, 3] (float32), decoded from history ≤ t (now, unless already pending)."""
        if self._pending is None:
            self._pending = self._predict()
        if self._stream is not None:   # prefetched on the side stream: wait for it here
            torch.cuda.current_stream(self.device).wait_stream(self._stream)
        return self._pending

    def critic_state(self) -> torch.Tensor:
        """[N, 3 R]: k̂ʰ_{t+1} − kʳ_t over the R rewarded slots (m) — the target of the next step's
        r_track, seen by the critic."""
        delta = self.command.to(self.env.keypoints.dtype) - self.env.keypoints
        return delta[:, self.rewarded_ids].reshape(self.env.num_envs, -1)

    def _take_pending(self) -> torch.Tensor | None:
        out, self._pending = self._pending, None
        if out is not None and self._stream is not None:
            main = torch.cuda.current_stream(self.device)
            main.wait_stream(self._stream)
            out.record_stream(main)   # allocated on the side stream, used (and freed) on this one
        return out

    def step(self) -> None:
        """Close the step t -> t+1 (after its reward, before its resets): log k̂ʰ_{t+1} against kʳ_{t+1}
        and keep state t+1 as the next history token."""
        prediction = self._take_pending()
        if prediction is None:   # nobody asked this step: decode anyway, one token per control step
            prediction = self._predict()
        prediction = prediction.to(self.env.keypoints.dtype)
        err_mm = (prediction - self.env.keypoints)[:, self.rewarded_ids].norm(dim=-1).mean(dim=-1) * 1000.0
        self.prediction = prediction
        self._keep_state(slice(None))
        self.steps += 1
        self.log = {"/track/pred_err_mm": err_mm.mean()}


class CommandManager:
    """The env's commands: ``cfg`` is the preset's ``reward.commands`` ({name: block}; the blocks are
    the assembly's, e.g. which Π_h artifact), ``given`` the factories handed to the env ({name: f(env)})."""

    def __init__(self, env, cfg: dict | None, given: dict | None) -> None:
        cfg, given = dict(cfg or {}), dict(given or {})
        missing = [n for n in cfg if n not in given]
        if missing:
            raise ConfigError(f"reward.commands.{missing[0]}: the reward preset needs this command, but the env was "
                              f"built without it (the stage-3 assembly, runners/stage3.py, hands it over)")
        unknown = [n for n in given if n not in cfg]
        if unknown:
            raise ConfigError(f"env: command '{unknown[0]}' was handed over, but reward.commands names only "
                              f"{sorted(cfg)}")
        self.terms = {name: given[name](env) for name in cfg}

    @property
    def names(self) -> list[str]:
        return list(self.terms)

    def __contains__(self, name: str) -> bool:
        return name in self.terms

    def get_term(self, name: str):
        if name not in self.terms:
            raise ConfigError(f"reward: no command '{name}' (reward.commands has {sorted(self.terms)})")
        return self.terms[name]

    def get_command(self, name: str) -> torch.Tensor:
        return self.get_term(name).command

    def reset(self, env_ids: torch.Tensor) -> None:
        for term in self.terms.values():
            term.reset(env_ids)

    def prefetch(self) -> None:
        for term in self.terms.values():
            term.prefetch()

    def step(self) -> None:
        for term in self.terms.values():
            term.step()

    def critic_state(self) -> list[torch.Tensor]:
        return [term.critic_state() for term in self.terms.values()]

    @property
    def log(self) -> dict[str, torch.Tensor]:
        return {k: v for term in self.terms.values() for k, v in term.log.items()}
