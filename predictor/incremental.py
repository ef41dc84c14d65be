"""Step-by-step decoding of Π_h for N parallel worlds (the RL loop's view of the predictor).

Every world streams one control step at a time: its fingertips, its object clouds, which objects
exist, and its goal label. Because attention is banded (L steps) and positions are relative (or an
absolute per-world step index), the keys/values of a token never change after it is computed; the
decoder keeps them in a ring buffer of the last L steps per layer and computes only the new step's
T = max_objects + 1 tokens. The result equals :meth:`Predictor.forward` over the same history
(tested to < 1e-4 in float32); cost per step does not grow with the history.

    inc = IncrementalPredictor(model, num_envs, device, dtype=torch.bfloat16)
    inc.reset(env_ids)                                   # index LongTensor or BoolTensor mask
    k_next = inc.step(kp[N,5,3], clouds[N,O,P,3], object_mask[N,O], label[N])   # -> [N,5,3]

A world's label must stay fixed between its resets (its cached tokens were embedded with it).

``num_objects`` (cached mode) streams only that many object slots instead of ``max_objects``: a
task with one object (grasp_lift) decodes 2 tokens per step instead of 6. This is the same function,
not an approximation: padded slots are masked as keys in every layer and there is no per-slot
embedding, so no real token's output ever depends on them (tested against the padded forward).
``cuda_graph=True`` (cached mode, CUDA only) captures the whole step in one CUDA graph after two
eager warm-up steps: all of its state is on the device (the ring head is a tensor, not a Python
int), inputs are copied into static buffers and the output is cloned out of the graph's buffer.
On a CPU device it falls back to the eager step (``graphed`` stays False): same function.

``mode="recompute"`` keeps the last ``history`` inputs instead and reruns the full forward every
step. With the default ``history`` = the receptive field R = layers*(L-1)+1 it is the same function
(up to float rounding); ``history=L`` is the released code's sliding window of L steps, a different
(cheaper to recompute, not cacheable) function that the benchmark times for comparison.
"""

from __future__ import annotations

import copy

import torch

from trackrl_core.errors import ConfigError
from predictor.model import NUM_FINGERTIPS, Predictor


def check_step_inputs(n: int, keypoints: torch.Tensor, clouds: torch.Tensor, object_mask: torch.Tensor) -> None:
    """The shapes a decoder's ``step`` takes for ``n`` worlds (one ConfigError naming the bad one)."""
    if keypoints.shape != (n, NUM_FINGERTIPS, 3):
        raise ConfigError(f"step: keypoints of shape {tuple(keypoints.shape)}, expected ({n}, 5, 3)")
    if clouds.dim() != 4 or clouds.shape[0] != n or clouds.shape[-1] != 3:
        raise ConfigError(f"step: clouds of shape {tuple(clouds.shape)}, expected ({n}, O, P, 3)")
    if object_mask.shape != clouds.shape[:2]:
        raise ConfigError(f"step: object_mask of shape {tuple(object_mask.shape)}, expected {tuple(clouds.shape[:2])}")


class IncrementalPredictor:
    def __init__(self, model: Predictor, num_envs: int, device: str | torch.device = "cpu",
                 dtype: torch.dtype = torch.float32, mode: str = "cached", check_labels: bool = True,
                 history: int | None = None, num_objects: int | None = None, cuda_graph: bool = False):
        if mode not in ("cached", "recompute"):
            raise ConfigError(f"IncrementalPredictor mode={mode!r}; expected 'cached' or 'recompute'")
        self.device = torch.device(device)
        self.model = copy.deepcopy(model).to(self.device).eval()
        if dtype != torch.float32:
            self.model.cast_(dtype)
        self.dtype, self.mode, self.num_envs = dtype, mode, int(num_envs)
        self.check_labels = check_labels
        c = self.model.cfg
        # ring length: L steps of keys/values, or the recomputed input history
        self.L = c.context if mode == "cached" else int(history or c.receptive_field)
        # object slots streamed per step (recompute reruns the model's own forward: all of them)
        self.O = int(num_objects) if num_objects is not None and mode == "cached" else c.max_objects
        if not 1 <= self.O <= c.max_objects:
            raise ConfigError(f"IncrementalPredictor num_objects={num_objects}: the model takes "
                              f"1..{c.max_objects} object slots (max_objects)")
        self.T = self.O + 1
        n, dev = self.num_envs, self.device
        self.head = 0                                           # ring slot the next step writes (recompute)
        self._head = torch.zeros((), dtype=torch.long, device=dev)   # the same, on the device (cached)
        self.t = torch.zeros(n, dtype=torch.long, device=dev)   # steps since the world's reset
        self.valid = torch.zeros(n, self.L, self.T, dtype=torch.bool, device=dev)
        if mode == "cached":
            shape = (c.layers, n, c.heads, self.L * self.T, c.hidden // c.heads)
            self.k = torch.zeros(shape, dtype=dtype, device=dev)
            self.v = torch.zeros(shape, dtype=dtype, device=dev)
        else:
            o, p = c.max_objects, c.num_points
            self.in_kp = torch.zeros(n, self.L, NUM_FINGERTIPS, 3, device=dev)
            self.in_clouds = torch.zeros(n, self.L, o, p, 3, device=dev)
            self.in_mask = torch.zeros(n, self.L, o, dtype=torch.bool, device=dev)
            self.in_t = torch.zeros(n, self.L, dtype=torch.long, device=dev)
        # static pieces of the attention mask: step distance of every ring slot, per head-slot
        self._slots = torch.arange(self.L, device=dev)
        tri = torch.arange(self.T, device=dev)
        self._tok = tri
        self._self = tri[None, :] == tri[:, None]                # [Tq, Tk]
        # CUDA graph of the cached step (static shapes: the ring buffer is static already)
        self.cuda_graph = bool(cuda_graph) and mode == "cached" and self.device.type == "cuda"
        self.graphed = False
        self._graph, self._eager_steps, self._static = None, 0, None

    @property
    def meta(self) -> dict:
        return self.model.meta

    def reset(self, env_ids: torch.Tensor | None = None) -> None:
        """Forget the history of ``env_ids`` (LongTensor of indices or BoolTensor mask; None = all)."""
        if env_ids is None:
            env_ids = torch.arange(self.num_envs, device=self.device)
        env_ids = torch.as_tensor(env_ids, device=self.device)
        if env_ids.dtype == torch.bool:
            if env_ids.shape != (self.num_envs,):
                raise ConfigError(f"reset: bool mask of shape {tuple(env_ids.shape)}, expected ({self.num_envs},)")
        self.valid[env_ids] = False
        self.t[env_ids] = 0

    @torch.no_grad()
    def step(self, keypoints: torch.Tensor, clouds: torch.Tensor, object_mask: torch.Tensor,
             label: torch.Tensor) -> torch.Tensor:
        """One control step for all worlds -> predicted next fingertips [N, 5, 3] (float32)."""
        m, n = self.model, self.num_envs
        check_step_inputs(n, keypoints, clouds, object_mask)
        if self.check_labels:
            m.check_label(label)
        kp = keypoints.float()
        clouds, object_mask = m.pad_objects(clouds.float(), object_mask.bool(), self.O)
        if self.mode == "recompute":
            s = self.head
            self.valid[:, s, :-1] = object_mask
            self.valid[:, s, -1] = True
            out = self._recompute(s, kp, clouds, object_mask, label)
            self.head = (s + 1) % self.L
            self.t += 1
            return out
        if self.cuda_graph:
            return self._graph_step(kp, clouds, object_mask, label)
        return self._cached(kp, clouds, object_mask, label)

    def _graph_step(self, kp, clouds, object_mask, label) -> torch.Tensor:
        """The cached step replayed from a CUDA graph (captured on the third call)."""
        if self._graph is None and self._eager_steps < 2:  # warm-up (cuBLAS handles, allocator): real steps
            self._eager_steps += 1
            return self._cached(kp, clouds, object_mask, label)
        if self._graph is None:
            with torch.inference_mode(False):   # normal tensors: copied into inside or outside inference mode
                self._static = [x.clone() for x in (kp, clouds, object_mask, label)]
            self._graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(self._graph):   # records only: the replay below runs the step
                self._static_out = self._cached(*self._static)
            self.graphed = True
        for buf, x in zip(self._static, (kp, clouds, object_mask, label)):
            buf.copy_(x)
        self._graph.replay()
        return self._static_out.clone()   # the next replay overwrites the graph's output buffer

    def _cached(self, kp, clouds, object_mask, label) -> torch.Tensor:
        """One step from the ring buffer; device ops only (no host state), so it can be captured."""
        m, T, s = self.model, self.T, self._head
        self.valid.index_copy_(1, s.view(1), torch.cat([object_mask, torch.ones_like(object_mask[:, :1])], 1)[:, None])
        x = m.embed(((kp - m.pos_mean) / m.pos_std).to(self.dtype),
                    ((clouds - m.pos_mean) / m.pos_std).to(self.dtype), label, self.t)
        mask = self._mask(s)
        ring = s * T + self._tok                     # this step's T slots of the ring
        last = len(m.blocks) - 1
        for i, blk in enumerate(m.blocks):
            q, k, v = blk.qkv_heads(x)
            self.k[i].index_copy_(2, ring, k)
            self.v[i].index_copy_(2, ring, v)
            if i == last:  # only the keypoint token's output is read: skip the object queries
                x = blk.finish(x[:, -1:], q[:, :, -1:], self.k[i], self.v[i], mask[:, :, -1:])
            else:
                x = blk.finish(x, q, self.k[i], self.v[i], mask)
        self._head.copy_((s + 1) % self.L)
        self.t += 1
        return m.decode(kp, m.head(m.ln_f(x[:, -1])))

    def _mask(self, s: torch.Tensor) -> torch.Tensor:
        """[N, heads|1, T, L*T] float mask over the ring: same rule as Predictor.attention_mask."""
        L, T = self.L, self.T
        delta = (s - self._slots) % L                                          # [L]
        cur = (delta == 0)[None, :, None]                                      # [1, L, 1]
        allowed = self.valid[:, None].expand(-1, T, -1, -1)                    # [N, Tq, L, Tk]
        allowed = allowed | (cur & self._self[:, None, :])[None]               # a token sees itself
        bias = self.model.step_bias(delta).to(self.dtype)                      # [h, L]
        bias = bias[:, None, :, None].expand(-1, T, L, T)                      # [h, Tq, L, Tk]
        mask = torch.where(allowed[:, None], bias[None], float("-inf"))
        return mask.reshape(self.num_envs, -1, T, L * T)

    def _recompute(self, s: int, kp, clouds, object_mask, label) -> torch.Tensor:
        self.in_kp[:, s], self.in_clouds[:, s], self.in_mask[:, s] = kp, clouds, object_mask
        self.in_t[:, s] = self.t
        order = (s + 1 + self._slots) % self.L                                 # oldest .. newest
        pred = self.model(self.in_kp[:, order], self.in_clouds[:, order], self.in_mask[:, order],
                          label, timestep=self.in_t[:, order], step_valid=self.valid[:, order, -1])
        return pred[:, -1]
