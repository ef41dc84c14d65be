"""The RL loop's Π_h decode step: bf16 KV cache, one fused attention per layer, one CUDA graph.

:class:`FusedDecoder` is the same function as :class:`predictor.IncrementalPredictor` in cached mode
(tested in float32 against it and against :meth:`Predictor.forward` over streams with resets), with the
same duck-typed API (``meta``, ``num_envs``, ``reset``, ``step``, ``cuda_graph``, ``graphed``), built
for one control step of many worlds at once, where every piece of work per step is a device op:

* **State.** Per layer a key and a value cache ``[N, heads, L*T, head_dim]`` (contiguous: the layout
  scaled_dot_product_attention reads without a copy; key ``j*T + k`` is token ``k`` of ring slot
  ``j``), a key-validity bitmap ``[N, L*T]``, the steps since each world's reset, and the ring head as
  a 0-dim device tensor. ``reset`` is a masked write (``index_fill_`` for indices, ``masked_fill_`` for
  a bool mask): no ``nonzero``, no host sync, so it can sit between graph replays.
* **Mask, once per step.** Query ``q`` of the new step may see key ``j`` if the key is valid (a real
  object or keypoint token of a step since the reset, within the band of L steps) or if it is ``q``
  itself (so a padded object's row is never empty). ``attention="sdpa"`` hands
  ``F.scaled_dot_product_attention`` that as a mask shared by all layers: for ``position: relative``
  the additive ``[N, heads, T, L*T]`` mask (the per-head step bias is part of it; at 16k worlds and
  two tokens a step that is 16 MB, 1.5 % of the keys and values each layer reads), for
  ``position: timestep`` a boolean ``[N, 1, T, L*T]`` one broadcast over the heads. Which kernel runs
  on an H100 (bf16, head_dim 64): flash attention takes no mask at all, so it is never picked; the
  cuDNN kernel where torch ranks it first on sm90 (recent cuDNN), else the memory-efficient (cutlass)
  kernel, both of which take the additive mask; the math path only where those refuse.
  ``attention="reduce"`` writes the attention out as a product-sum and softmax over the L*T keys
  (in float32) for ``torch.compile`` to fuse with the mask: one CTA per (world, head) with a
  2x32 problem is what the fused kernels above spend on this shape, and the benchmark shows which
  wins (``benchmarks/predictor_latency.py``).
* **Compile** (``compile=<mode>``): the embedding, each layer's q/k/v and each layer's attention +
  MLP are compiled as separate functions (static shapes; the weights are their inputs, so the six
  layers share one compiled graph); the ring writes stay eager between them (an in-place write of a
  compiled function's input could become a copy of the whole cache).
* **CUDA graph** (``cuda_graph=True``, CUDA only; eager elsewhere): after two eager warm-up steps
  (cuBLAS handles, compilation) the whole step is captured once; inputs are copied into static
  buffers (from the first step on, compiled or graphed), the output is cloned out of the graph's
  buffer. Compiled or graphed, the step runs outside inference mode whatever the caller's mode (it
  writes only its own state), so a compiled piece never meets other tensors than those it was
  compiled for.

``num_objects`` streams only the task's object slots (as in the ring decoder). Weights and caches in
``dtype`` (bfloat16 on CUDA in the RL loop), normalisation and the output in float32.
"""

from __future__ import annotations

import contextlib
import copy

import torch
import torch.nn.functional as F

from trackrl_core.errors import ConfigError
from predictor.incremental import check_step_inputs
from predictor.model import Predictor

ATTENTION = ("sdpa", "reduce")
COMPILE_MODES = ("default", "max-autotune-no-cudagraphs")   # the graph is ours: no inductor CUDA graphs


def _embed(m: Predictor, kp, clouds, label, t, dtype: torch.dtype):
    """Normalised inputs -> the new step's tokens [N, T, hidden] (all object slots encoded: no sync)."""
    return m.embed(((kp - m.pos_mean) / m.pos_std).to(dtype), ((clouds - m.pos_mean) / m.pos_std).to(dtype),
                   label, t)


def _qkv(blk, x):
    return blk.qkv_heads(x)


def _out_sdpa(blk, x, q, k, v, mask):
    return blk.residual(x, F.scaled_dot_product_attention(q, k, v, attn_mask=mask))


def _out_reduce(blk, x, q, k, v, allowed, bias):
    """Attention as a product-sum over the keys (float32): q [N,h,Tq,d], k/v [N,h,S,d], allowed [N,Tq,S]
    bool, bias [h,S] -> the block's output. Eager it materialises [N,h,Tq,S,d]; compiled it does not."""
    s = (q.float().unsqueeze(-2) * k.float().unsqueeze(-3)).sum(-1) * q.shape[-1] ** -0.5
    s = (s + bias.float()[:, None, :]).masked_fill(~allowed[:, None], float("-inf"))
    p = torch.softmax(s, dim=-1)
    a = (p.unsqueeze(-1) * v.float().unsqueeze(-3)).sum(-2)
    return blk.residual(x, a.to(q.dtype))


def _readout(m: Predictor, kp, x):
    return m.decode(kp, m.head(m.ln_f(x[:, -1])))


class FusedDecoder:
    def __init__(self, model: Predictor, num_envs: int, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32, num_objects: int | None = None, check_labels: bool = True,
                 cuda_graph: bool = False, attention: str = "sdpa", compile: str | None = None):
        if attention not in ATTENTION:
            raise ConfigError(f"FusedDecoder attention={attention!r}; expected one of {ATTENTION}")
        if compile is not None and compile not in COMPILE_MODES:
            raise ConfigError(f"FusedDecoder compile={compile!r}; expected null or one of {COMPILE_MODES}")
        self.device = torch.device(device)
        self.model = copy.deepcopy(model).to(self.device).eval()
        if dtype != torch.float32:
            self.model.cast_(dtype)
        c = self.model.cfg
        self.dtype, self.num_envs, self.check_labels = dtype, int(num_envs), bool(check_labels)
        self.attention, self.compile_mode = attention, compile
        self.L = c.context
        self.O = int(num_objects) if num_objects is not None else c.max_objects
        if not 1 <= self.O <= c.max_objects:
            raise ConfigError(f"FusedDecoder num_objects={num_objects}: the model takes 1..{c.max_objects} "
                              f"object slots (max_objects)")
        self.T = self.O + 1
        self.S = self.L * self.T                                   # keys in the band
        n, dev, hd = self.num_envs, self.device, c.hidden // c.heads
        with torch.inference_mode(False):   # normal tensors (written in place outside inference mode)
            self._alloc(c.layers, n, c.heads, hd, dtype, dev)
        self._relative = c.position == "relative"
        fns = {"embed": _embed, "qkv": _qkv, "out": _out_sdpa if attention == "sdpa" else _out_reduce,
               "readout": _readout}
        if compile is not None:
            fns = {k: torch.compile(f, mode=compile, dynamic=False) for k, f in fns.items()}
        self._fn = fns
        self.cuda_graph = bool(cuda_graph) and self.device.type == "cuda"
        self.graphed = False
        self._graph, self._warm, self._static, self._static_out = None, 0, None, None

    def _alloc(self, layers: int, n: int, heads: int, hd: int, dtype: torch.dtype, dev: torch.device) -> None:
        self.k = torch.zeros(layers, n, heads, self.S, hd, dtype=dtype, device=dev)
        self.v = torch.zeros_like(self.k)
        self.valid = torch.zeros(n, self.S, dtype=torch.bool, device=dev)
        self.t = torch.zeros(n, dtype=torch.long, device=dev)      # steps since the world's reset
        self.head = torch.zeros((), dtype=torch.long, device=dev)  # ring slot the next step writes
        self._tok = torch.arange(self.T, device=dev)
        self._key = torch.arange(self.S, device=dev)
        self._key_slot = self._key // self.T                       # ring slot of every key

    @property
    def meta(self) -> dict:
        return self.model.meta

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Forget the history of ``env_ids`` (LongTensor of indices or BoolTensor mask; None = all)."""
        with torch.inference_mode(False):   # the state is written in place: normal tensors, outside it
            self._reset(env_ids)

    def _reset(self, env_ids) -> None:
        if env_ids is None:
            self.valid.zero_()
            self.t.zero_()
            return
        env_ids = torch.as_tensor(env_ids, device=self.device)
        if env_ids.dtype == torch.bool:
            if env_ids.shape != (self.num_envs,):
                raise ConfigError(f"reset: bool mask of shape {tuple(env_ids.shape)}, expected ({self.num_envs},)")
            self.valid.masked_fill_(env_ids[:, None], False)
            self.t.masked_fill_(env_ids, 0)
        else:
            env_ids = env_ids.long().view(-1)
            self.valid.index_fill_(0, env_ids, False)
            self.t.index_fill_(0, env_ids, 0)

    @torch.no_grad()
    def step(self, keypoints: torch.Tensor, clouds: torch.Tensor, object_mask: torch.Tensor,
             label: torch.Tensor) -> torch.Tensor:
        """One control step for all worlds -> predicted next fingertips [N, 5, 3] (float32)."""
        m, n = self.model, self.num_envs
        check_step_inputs(n, keypoints, clouds, object_mask)
        if self.check_labels:   # a host sync: speed.per_step_checks
            m.check_label(label)
        clouds, object_mask = m.pad_objects(clouds.float(), object_mask.bool(), self.O)
        args = (keypoints.float(), clouds, object_mask, label)
        # Compiled or graphed, the step runs outside inference mode (the caller may or may not be in it) on
        # the same input buffers: the compiled functions' guards then see the same kind of tensors on every
        # call, so nothing recompiles (least of all inside the graph's capture). Eager, it runs in the
        # caller's mode, as the ring decoder does (the same kernels: the same floats).
        fixed = self.cuda_graph or self.compile_mode is not None
        with torch.inference_mode(False) if fixed else contextlib.nullcontext():
            if self._static is None and fixed:
                self._static = [x.clone() for x in args]
            if self._static is not None:
                for buf, x in zip(self._static, args):
                    buf.copy_(x)
                args = self._static
            if not self.cuda_graph:
                return self._step(*args)
            if self._graph is None and self._warm < 2:   # warm-up (cuBLAS handles, allocator, compile): real steps
                self._warm += 1
                return self._step(*args)
            if self._graph is None:
                self._graph = torch.cuda.CUDAGraph()
                with torch.cuda.graph(self._graph):   # records only: the replay below runs the step
                    self._static_out = self._step(*args)
                self.graphed = True
            self._graph.replay()
            return self._static_out.clone()   # the next replay overwrites the graph's output buffer

    def _mask(self, ring: torch.Tensor):
        """What the attention of this step takes: (sdpa) its mask, (reduce) (allowed [N,T,S], bias [h,S])."""
        allowed = self.valid[:, None, :] | (self._key[None, :] == ring[:, None])[None]        # [N, T, S]
        h = self.model.cfg.heads
        delta = (self.head - self._key_slot) % self.L                                         # [S] step distance
        bias = self.model.rel_bias[:, delta] if self._relative else torch.zeros(h, self.S, device=self.device)
        if self.attention == "reduce":
            return allowed, bias
        if not self._relative:
            return (allowed[:, None],)                                                        # bool [N,1,T,S]
        return (torch.where(allowed[:, None], bias.to(self.dtype)[None, :, None, :], float("-inf")),)

    def _step(self, kp, clouds, object_mask, label) -> torch.Tensor:
        """One step from the caches; device ops only (no host state), so it can be captured."""
        m, fn, T = self.model, self._fn, self.T
        ring = self.head * T + self._tok                            # this step's T keys
        self.valid.index_copy_(1, ring, torch.cat([object_mask, torch.ones_like(object_mask[:, :1])], 1))
        x = fn["embed"](m, kp, clouds, label, self.t, self.dtype)
        mask = self._mask(ring)
        last = len(m.blocks) - 1
        for i, blk in enumerate(m.blocks):
            q, k, v = fn["qkv"](blk, x)
            self.k[i].index_copy_(2, ring, k)
            self.v[i].index_copy_(2, ring, v)
            if i == last:   # only the keypoint token's output is read: skip the object queries
                x = fn["out"](blk, x[:, -1:], q[:, :, -1:], self.k[i], self.v[i], *self._last(mask))
            else:
                x = fn["out"](blk, x, q, self.k[i], self.v[i], *mask)
        self.head.copy_((self.head + 1) % self.L)
        self.t += 1
        return fn["readout"](m, kp, x)

    def _last(self, mask: tuple) -> tuple:
        """The mask of the keypoint query alone (the last layer's)."""
        if self.attention == "reduce":
            return mask[0][:, -1:], mask[1]
        return (mask[0][:, :, -1:],)
