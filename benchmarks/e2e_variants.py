"""The variants of ``benchmarks/e2e_speed.py``: a variant is options joined by ``+``, each option a
few Hydra overrides of the run config (``default`` = the config as it is).

``before``: the speed defaults before issue 31 (the ring decoder without its graph, the plain update),
the reference of today's defaults (``default``: the fused Π_h decoder in one CUDA graph; fused Adam,
compile and the pool-first PointNet on CUDA).
Step loop: ``baseline`` host syncs every control step (``speed.per_step_checks``: the behaviour before
issue 13), ``graph`` / ``nograph`` Π_h's step as a CUDA graph or not, ``ring`` the ring decoder
(``speed.pi_h_decoder=ring``), ``picompile`` the fused decoder compiled, ``pireduce`` its product-sum
attention instead of SDPA, ``prefetch`` Π_h on a side stream overlapping the physics, ``fp32pi`` Π_h in
float32.
PPO update (issues 23 and 31, ``conf/speed``): ``fused`` / ``nofused`` fused Adam on / off, ``compile`` /
``compilemax`` / ``nocompile`` torch.compile of actor and critic (mode default /
max-autotune-no-cudagraphs, static shapes; off), ``poolfirst`` / ``nopoolfirst`` the PointNet's last
activation after its max-pool (or not), ``sharepn`` one PointNet for actor and critic (a different
model: a speed bound, not a drop-in), ``bf16`` / ``fp32`` rsl-rl's mixed-precision update on / off
(``scale=gpu`` turns it on).
Sample reuse: ``mb<K>k`` PPO minibatch of K*1024 samples (released code 32768 = ``mb32k``; ``mb160k``
= 163,840 = one minibatch at 16k worlds x 10 steps), ``e<N>`` N learning epochs (5 × 32k, 4 × 64k and
2 × 163k are ``e5+mb32k``, ``e4+mb64k``, ``e2+mb160k``).
"""

from __future__ import annotations

import re
from pathlib import Path

from trackrl_core.stage import CONF_DIR, compose, to_dict

OPTIONS = {
    "default": [],
    "baseline": ["speed.per_step_checks=true"],
    "before": ["speed.pi_h_decoder=ring", "speed.pi_h_graph=false", "speed.fused_adam=false", "speed.compile=null",
               "speed.pool_first=false"],
    "graph": ["speed.pi_h_graph=true"],
    "nograph": ["speed.pi_h_graph=false"],
    "ring": ["speed.pi_h_decoder=ring"],
    "picompile": ["speed.pi_h_compile=default"],
    "pireduce": ["speed.pi_h_attention=reduce"],
    "prefetch": ["speed.pi_h_prefetch=true"],
    "fp32pi": ["reward.commands.pi_h.dtype=float32"],
    "bf16": ["++agent.algorithm.use_mixed_precision=true"],
    "fp32": ["++agent.algorithm.use_mixed_precision=false"],
    "fused": ["speed.fused_adam=true"],
    "nofused": ["speed.fused_adam=false"],
    "compile": ["speed.compile=default"],
    "compilemax": ["speed.compile=max-autotune-no-cudagraphs"],
    "nocompile": ["speed.compile=null"],
    "poolfirst": ["speed.pool_first=true"],
    "nopoolfirst": ["speed.pool_first=false"],
    "sharepn": ["speed.share_pointnet=true"],
}
LADDER = ["before", "before+graph", "default+nocompile", "default", "default+picompile",
          "default+picompile+pireduce", "default+prefetch", "default+e2+mb160k"]


def variant_overrides(variant: str) -> list[str]:
    out = []
    for opt in variant.split("+"):
        mb, ep = re.fullmatch(r"mb(\d+)k", opt), re.fullmatch(r"e(\d+)", opt)
        if mb and int(mb.group(1)) > 0:
            out.append(f"agent.minibatch_size={int(mb.group(1)) * 1024}")
        elif ep and int(ep.group(1)) > 0:
            out.append(f"agent.algorithm.num_learning_epochs={int(ep.group(1))}")
        elif opt in OPTIONS:
            out += OPTIONS[opt]
        else:
            raise SystemExit(f"--variants: unknown option {opt!r} in {variant!r}; known: "
                             f"{', '.join(OPTIONS)}, mb<K>k, e<N>")
    return out


def predictor_overrides(spec: str, workdir: Path) -> tuple[list[str], str]:
    """Hydra overrides that give the Π_h command the predictor ``spec``; and its description."""
    presets = sorted(f.stem for f in (CONF_DIR / "predictor").glob("*.yaml"))
    preset = spec[len("random-"):] if spec.startswith("random-") else spec
    if not Path(spec).is_file() and preset not in presets:
        raise SystemExit(f"--predictor {spec}: neither a predictor.mcap file nor a preset "
                         f"({', '.join(presets)}, or random-<preset>)")
    if spec.startswith("random-"):
        from trackrl_core.artifacts import ArtifactWriter
        from predictor import SCHEMA_VERSION, STAGE, build_model

        model = build_model(to_dict(compose("run", [f"predictor={preset}"]))["predictor"]["model"])
        path = workdir / f"{spec}.mcap"
        with ArtifactWriter(path, stage=STAGE, schema_version=SCHEMA_VERSION, config={"random": preset}) as w:
            w.attach_torch("model.pt", {"model_config": model.cfg.to_dict(), "state_dict": model.state_dict()})
        n = sum(p.numel() for p in model.parameters())
        return [f"reward.commands.pi_h.artifact={path}"], f"{preset} preset, random weights ({n / 1e6:.2f} M)"
    if Path(spec).is_file():
        return [f"reward.commands.pi_h.artifact={Path(spec).resolve()}"], spec
    return [f"predictor={spec}"], f"{spec} preset (stage-2 cache)"
