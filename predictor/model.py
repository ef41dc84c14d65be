"""Π_h, the human-motion predictor: a causal transformer over a stream of per-step tokens.

Tokens of control step t (``T = max_objects + 1`` of them, in this order)::

    [object_0 .. object_{O-1}, keypoints]      object_k = PointNet(cloud_k)   keypoints = Linear(15)

Each token also gets a type embedding (object / keypoints) and the goal-label embedding (the label
is folded into every token, so it can never fall out of the attention band). The output read from
the keypoint token of step t is the 5 fingertips at t+1.

Attention is *banded causal* over steps: a token of step t attends to the tokens of steps
t-L+1 .. t (L = ``context``; all tokens of step t see each other, so the output does not depend on
the order of the object slots), never to padded objects or to steps before the world's first step. Positions enter as a learned per-head bias on the step
distance t - t' (``position: relative``) or, like the authors' code, as a learned embedding of the
absolute step index within the sequence (``position: timestep``, clamped at ``max_timestep``).
Either way a token's keys/values never change once computed, so a world's stream can be decoded one
step at a time with a ring buffer of the last L steps (:mod:`predictor.incremental`) and
give exactly what the batched training forward gives on the same history.

Stacking layers widens what an output depends on to R = layers * (L-1) + 1 steps
(``receptive_field``): training therefore scores a position only if its window holds its whole
stream history, i.e. the window starts at the sequence start or the position is >= R-1 steps in
(:mod:`predictor.data`).

Inputs and outputs are in the table frame (metres); normalisation (training-split statistics) lives
in buffers of the model: clouds and keypoints share one per-axis mean/std so that their geometry
stays consistent. ``output: delta`` predicts k_{t+1} = k_t + std_Δ * head (k_t is the *input*, so a
model trained on noisy inputs learns to pull a drifting stream back); ``absolute`` predicts
k_{t+1} = mean + std * head (released code).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import torch
import torch.nn.functional as F
from torch import nn

from trackrl_core.errors import ConfigError

NUM_FINGERTIPS = 5
KP_DIM = NUM_FINGERTIPS * 3
POSITIONS = ("relative", "timestep")
OUTPUTS = ("delta", "absolute")


@dataclass
class ModelConfig:
    context: int = 16            # L, control steps each token sees (paper 16; code 8)
    layers: int = 6
    heads: int = 8
    hidden: int = 512
    mlp_ratio: int = 4
    pointnet: list[int] = field(default_factory=lambda: [64, 128, 256])  # per-point MLP widths
    max_objects: int = 5
    num_points: int = 100
    vocab: int = 22              # goal labels 0..21 (trackrl_core.objects.NUM_LABELS)
    position: str = "relative"   # relative | timestep
    max_timestep: int = 256      # timestep embeddings (position=timestep); later steps clamp
    output: str = "delta"        # delta | absolute
    fps: float = 20.0

    @classmethod
    def from_dict(cls, d: dict) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"predictor.model: unknown keys {sorted(unknown)}; known: {sorted(known)}")
        c = cls(**{k: (list(v) if k == "pointnet" else v) for k, v in d.items()})
        c.validate()
        return c

    def validate(self) -> None:
        if self.position not in POSITIONS:
            raise ConfigError(f"predictor.model.position={self.position!r}; expected one of {POSITIONS}")
        if self.output not in OUTPUTS:
            raise ConfigError(f"predictor.model.output={self.output!r}; expected one of {OUTPUTS}")
        if self.hidden % self.heads:
            raise ConfigError(f"predictor.model.hidden={self.hidden} is not divisible by heads={self.heads}")
        for k in ("context", "layers", "heads", "hidden", "max_objects", "num_points", "vocab"):
            if int(getattr(self, k)) < 1:
                raise ConfigError(f"predictor.model.{k}={getattr(self, k)} must be >= 1")

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def tokens_per_step(self) -> int:
        return self.max_objects + 1

    @property
    def receptive_field(self) -> int:
        """Steps an output depends on: each layer looks L-1 steps further back."""
        return self.layers * (self.context - 1) + 1


class PointNet(nn.Module):
    """Shared per-point MLP (ReLU, as in PointNet), max-pool over points, linear to the token width.

    With ``mask`` only the real objects are encoded (padded slots get zeros: they are never
    attended to, so their content does not matter) - half the work on typical scenes."""

    def __init__(self, widths: list[int], hidden: int):
        super().__init__()
        layers, d = [], 3
        for w in widths:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        # the last ReLU is applied after the max-pool: relu(max(x)) == max(relu(x)) exactly, and
        # it saves a pass over the widest per-point activations
        self.mlp = nn.Sequential(*layers[:-1])
        self.out = nn.Linear(d, hidden)

    def _encode(self, points: torch.Tensor) -> torch.Tensor:
        return self.out(torch.relu(self.mlp(points).max(dim=-2).values))

    def forward(self, points: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """[..., P, 3] (mask [...]) -> [..., hidden]."""
        if mask is None:
            return self._encode(points)
        out = points.new_zeros(*points.shape[:-2], self.out.out_features)
        out[mask] = self._encode(points[mask]).to(out.dtype)
        return out


class Block(nn.Module):
    """Pre-LN transformer block; attention gets its (band + padding + bias) mask from outside."""

    def __init__(self, hidden: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.heads = heads
        self.ln1 = nn.LayerNorm(hidden)
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.proj = nn.Linear(hidden, hidden)
        self.ln2 = nn.LayerNorm(hidden)
        self.mlp = nn.Sequential(nn.Linear(hidden, mlp_ratio * hidden), nn.GELU(),
                                 nn.Linear(mlp_ratio * hidden, hidden))

    def qkv_heads(self, x: torch.Tensor):
        """[B, S, H] -> q, k, v each [B, heads, S, H/heads]."""
        b, s, h = x.shape
        q, k, v = self.qkv(self.ln1(x)).view(b, s, 3, self.heads, h // self.heads).permute(2, 0, 3, 1, 4)
        return q, k, v

    def finish(self, x: torch.Tensor, q, k, v, mask: torch.Tensor) -> torch.Tensor:
        """Residual attention over keys ``k``/``v`` (any length) then the MLP, for queries ``x``."""
        return self.residual(x, F.scaled_dot_product_attention(q, k, v, attn_mask=mask.to(q.dtype)))

    def residual(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """The block after its attention: ``x`` [B, S, H] plus the projected heads ``a`` [B, heads, S, H/heads],
        then the MLP (the fused decoder calls it after an attention of its own)."""
        b, _, s, _ = a.shape
        x = x + self.proj(a.transpose(1, 2).reshape(b, s, -1))
        return x + self.mlp(self.ln2(x))


class Predictor(nn.Module):
    """Π_h. ``forward`` is the batched (training) function; ``meta`` says how to feed it."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        cfg.validate()
        self.cfg = cfg
        h = cfg.hidden
        self.kp_embed = nn.Linear(KP_DIM, h)
        self.pointnet = PointNet(cfg.pointnet, h)
        self.type_embed = nn.Parameter(torch.zeros(2, h))     # 0 object, 1 keypoints
        self.label_embed = nn.Embedding(cfg.vocab, h)
        if cfg.position == "relative":
            self.rel_bias = nn.Parameter(torch.zeros(cfg.heads, cfg.context))
        else:
            self.time_embed = nn.Embedding(cfg.max_timestep, h)
        self.blocks = nn.ModuleList(Block(h, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.layers))
        self.ln_f = nn.LayerNorm(h)
        self.head = nn.Linear(h, KP_DIM)
        nn.init.normal_(self.type_embed, std=0.02)
        nn.init.normal_(self.label_embed.weight, std=0.02)
        nn.init.zeros_(self.head.weight)  # start as "constant position" (delta) / mean (absolute)
        nn.init.zeros_(self.head.bias)
        # normalisation (set from the training split by set_normalization); table frame, metres
        self.register_buffer("pos_mean", torch.zeros(3))
        self.register_buffer("pos_std", torch.ones(3))
        self.register_buffer("out_std", torch.ones(3))

    # -- metadata / normalisation ------------------------------------------------------------
    @property
    def meta(self) -> dict:
        c = self.cfg
        return {"context": c.context, "max_objects": c.max_objects, "num_points": c.num_points,
                "vocab": c.vocab, "fps": c.fps, "position": c.position, "output": c.output,
                "tokens_per_step": c.tokens_per_step, "receptive_field": c.receptive_field}

    def set_normalization(self, pos_mean, pos_std, out_std) -> None:
        for name, v in (("pos_mean", pos_mean), ("pos_std", pos_std), ("out_std", out_std)):
            getattr(self, name).copy_(torch.as_tensor(v, dtype=torch.float32).clamp_min(1e-6)
                                      if name != "pos_mean" else torch.as_tensor(v, dtype=torch.float32))

    def cast_(self, dtype: torch.dtype) -> "Predictor":
        """Cast the weights (not the fp32 normalisation buffers) for low-precision decoding."""
        for p in self.parameters():
            p.data = p.data.to(dtype)
        return self

    def normalization(self) -> dict:
        return {k: getattr(self, k).detach().cpu().numpy() for k in ("pos_mean", "pos_std", "out_std")}

    # -- pieces shared by the batched and the incremental path -------------------------------
    def check_label(self, label: torch.Tensor) -> None:
        if label.numel() and (bool((label < 0).any()) or bool((label >= self.cfg.vocab).any())):
            bad = label[(label < 0) | (label >= self.cfg.vocab)].unique().tolist()
            raise ConfigError(f"predictor: goal label(s) {bad} outside the trained vocabulary "
                              f"0..{self.cfg.vocab - 1} (DexYCB object ids 1-21, 0 = none)")

    def pad_objects(self, clouds: torch.Tensor, obj_mask: torch.Tensor, slots: int | None = None):
        """Pad the object axis (dim -3 of clouds, -1 of mask) to ``slots`` (default ``max_objects``)."""
        o, m = clouds.shape[-3], slots or self.cfg.max_objects
        if o > m:
            raise ConfigError(f"predictor: {o} object slots given, at most {m} are streamed "
                              f"(max_objects {self.cfg.max_objects}; num_objects of the decoder)")
        if o < m:
            clouds = F.pad(clouds, (0, 0, 0, 0, 0, m - o))
            obj_mask = F.pad(obj_mask, (0, m - o), value=False)
        return clouds, obj_mask

    def embed(self, kp_n: torch.Tensor, clouds_n: torch.Tensor, label: torch.Tensor,
              timestep: torch.Tensor | None, obj_mask: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised inputs [..., 5, 3], [..., O, P, 3], label [B], timestep [...] -> tokens
        [..., T, hidden] (leading dims ``B`` or ``B, W``). ``obj_mask`` skips padded objects."""
        obj = self.pointnet(clouds_n, obj_mask) + self.type_embed[0]
        kp = self.kp_embed(kp_n.flatten(-2)) + self.type_embed[1]
        x = torch.cat([obj, kp.unsqueeze(-2)], dim=-2)
        lab = self.label_embed(label)
        x = x + lab.view(lab.shape[0], *([1] * (x.dim() - 2)), lab.shape[-1])
        if self.cfg.position == "timestep":
            t = timestep.clamp(0, self.cfg.max_timestep - 1)
            x = x + self.time_embed(t).unsqueeze(-2)
        return x

    def step_bias(self, delta: torch.Tensor) -> torch.Tensor:
        """Per-head additive bias for step distances ``delta`` (any shape, values 0..L-1)."""
        if self.cfg.position == "relative":
            return self.rel_bias[:, delta]
        return torch.zeros((self.cfg.heads, *delta.shape), device=delta.device)

    def decode(self, kp_in: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """Head output (float) -> next fingertips in metres."""
        d = out.float().view(*out.shape[:-1], NUM_FINGERTIPS, 3)
        if self.cfg.output == "delta":
            return kp_in + d * self.out_std
        return self.pos_mean + d * self.pos_std

    # -- batched forward (training, evaluation, full recompute) -------------------------------
    def forward(self, kp: torch.Tensor, clouds: torch.Tensor, obj_mask: torch.Tensor,
                label: torch.Tensor, timestep: torch.Tensor | None = None,
                step_valid: torch.Tensor | None = None) -> torch.Tensor:
        """kp [B, W, 5, 3], clouds [B, W, O, P, 3], obj_mask [B, W, O] bool, label [B] long,
        timestep [B, W] (absolute step in the sequence; default 0..W-1), step_valid [B, W] bool
        (False = before the world's first step: those steps are never attended to).
        Returns the predicted next fingertips [B, W, 5, 3] (table frame, metres)."""
        b, w = kp.shape[:2]
        dev = kp.device
        self.check_label(label)
        clouds, obj_mask = self.pad_objects(clouds, obj_mask)
        if timestep is None:
            timestep = torch.arange(w, device=dev).expand(b, w)
        wdt = self.head.weight.dtype  # bf16 after cast_() (decoding); autocast handles training
        kp_n = ((kp - self.pos_mean) / self.pos_std).to(wdt)
        x = self.embed(kp_n, ((clouds - self.pos_mean) / self.pos_std).to(wdt), label, timestep,
                       obj_mask if self.training else None)
        t_tok = self.cfg.tokens_per_step
        x = x.reshape(b, w * t_tok, -1)
        key_valid = torch.cat([obj_mask, torch.ones_like(obj_mask[..., :1])], dim=-1)
        if step_valid is not None:
            key_valid = key_valid & step_valid.unsqueeze(-1)
        mask = self.attention_mask(w, key_valid.reshape(b, w * t_tok))
        for blk in self.blocks:
            q, k, v = blk.qkv_heads(x)
            x = blk.finish(x, q, k, v, mask)
        out = self.head(self.ln_f(x.view(b, w, t_tok, -1)[:, :, -1]))
        return self.decode(kp, out)

    def attention_mask(self, w: int, key_valid: torch.Tensor) -> torch.Tensor:
        """Float mask [B, heads|1, S, S] (S = w * T): band of L steps (all tokens of the same step
        see each other), padded keys removed (a token always sees itself, so no row is empty),
        plus the step bias."""
        t_tok, dev = self.cfg.tokens_per_step, key_valid.device
        step = torch.arange(w, device=dev).repeat_interleave(t_tok)
        delta = step[:, None] - step[None, :]
        allowed = (delta >= 0) & (delta < self.cfg.context)
        eye = torch.eye(w * t_tok, dtype=torch.bool, device=dev)
        allowed = allowed & (key_valid[:, None, :] | eye)                      # [B, S, S]
        bias = self.step_bias(delta.clamp(0, self.cfg.context - 1))           # [h, S, S]
        return torch.where(allowed[:, None], bias[None], -math.inf)


def build_model(model_cfg: dict | ModelConfig) -> Predictor:
    cfg = model_cfg if isinstance(model_cfg, ModelConfig) else ModelConfig.from_dict(dict(model_cfg))
    return Predictor(cfg)
