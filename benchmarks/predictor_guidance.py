"""Π_h guidance of several predictor artifacts side by side (predictor/guidance.py, guidance_far.py).

    python benchmarks/predictor_guidance.py outputs/artifacts/predictor/*/predictor.mcap [--png out.png]
    python benchmarks/predictor_guidance.py <predictor.mcap>... --far-only [--motion <human_motion.mcap>]

The table from far starts (predictor/guidance_far.py: still / moving-away / robot-shaped histories
0.15-0.5 m from the object) is printed for every artifact side by side with the goal's misses; an
artifact written before that table existed gets it computed now from its model, on the validation
scenes of its human_motion artifact (found in the cache by digest, or ``--motion``), with the
``guidance_far`` settings of conf/predictor/paper.yaml.

Reads the guidance table stage 2 stored in each artifact's ``/predictor/metrics`` (no recompute)
and prints, per artifact, its training noise and, per robot-like history and horizon H, the
model's fingertip-to-object distance at the human's grasp frame (mm) and reach fraction, next to
constant velocity / constant position; then the one-step error (clean inputs) for contrast.
``--png`` draws the model rows of every artifact in one figure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def load(path: str) -> tuple[str, dict, dict]:
    from trackrl_core.artifacts import Artifact

    art = Artifact(path)
    m = next(art.messages("/predictor/metrics"))
    tc = (art.meta.config or {}).get("train", {})
    mc = (art.meta.config or {}).get("model", {})
    name = (f"{Path(path).parent.name[:8]} L{mc.get('layers')}x{mc.get('hidden')} σ={tc.get('input_noise')} "
            f"cloud σ={tc.get('cloud_noise')} subsample={tc.get('object_subsample')}")
    return name, m["eval"], tc


def motion_of(path: str, given: str | None):
    from trackrl_core.artifacts import Artifact

    if given:
        return given
    want = Artifact(path).meta.upstream.get("human_motion")
    for cand in sorted(Path(path).resolve().parents[2].glob("human_motion/*/human_motion.mcap")):
        if Artifact(cand).digest == want:
            return str(cand)
    raise SystemExit(f"{path}: its human_motion artifact (digest {want}) is not in the cache next to it; "
                     f"give it with --motion")


def far_table(path: str, ev: dict, motion: str | None) -> dict:
    """The artifact's far-start table, computed now from its model if it has none."""
    if ev.get("guidance_far"):
        return ev["guidance_far"]
    from predictor.artifact import load_predictor
    from predictor.data import load_motion
    from predictor.guidance_far import far_guidance_eval
    from trackrl_core.stage import compose, to_dict

    cfg = to_dict(compose("predictor_train"))["predictor"]["eval"]["guidance_far"]
    data = load_motion(motion_of(path, motion))
    return far_guidance_eval(load_predictor(path), data, data.sequences(1), cfg)


def print_far(rows: list[tuple[str, dict]]) -> None:
    from predictor.guidance_far import far_guidance_gate

    kinds = list(dict.fromkeys(k for _, g in rows for k in g.get("table", {})))
    print("guidance from far starts: reach (fraction within the reach distance in the rollout) / end mm / cos")
    print(f"   {'history':11s} {'m':>5s} " + "".join(f"{name[:26]:>28s}" for name, _ in rows))
    for kind in kinds:
        for d in dict.fromkeys(d for _, g in rows for d in g.get("table", {}).get(kind, {})):
            cells = []
            for _, g in rows:
                c = g.get("table", {}).get(kind, {}).get(d)
                cells.append(f"{c['reach']:>10.2f} / {c['end_mm']:6.0f} / {c['cos']:5.2f}" if c else f"{'-':>28s}")
            print(f"   {kind:11s} {d:>5s} " + "".join(cells))
    for name, g in rows:
        misses = far_guidance_gate(g)
        print(f"   goal (>= 0.8 at 0.15/0.3 m, >= 0.5 at 0.5 m) {name[:40]}: "
              + ("met" if not misses else "missed: " + ", ".join(misses)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("artifacts", nargs="+")
    p.add_argument("--png", default=None)
    p.add_argument("--far-only", action="store_true", help="only the table from far starts")
    p.add_argument("--motion", default=None, help="human_motion.mcap for artifacts without a far-start table")
    args = p.parse_args(argv)
    import torch

    torch.set_num_threads(1)
    rows = [load(a) for a in args.artifacts]
    print_far([(name, far_table(path, ev, args.motion)) for path, (name, ev, _) in zip(args.artifacts, rows)])
    if args.far_only:
        return 0
    for name, ev, _ in rows:
        g = ev.get("guidance")
        print(f"== {name}")
        if not g or not g.get("table"):
            print("   (no guidance table in this artifact)")
            continue
        one = ev.get("one_step_mm", {})
        if "model" in one:
            print(f"   one-step (clean inputs) mm: model {sum(one['model']) / 5:.2f}, constant velocity "
                  f"{sum(one['constant_velocity']) / 5:.2f}")
        print(f"   human at grasp: {g['human_surf_mm']:.1f} mm;  surf mm / reach at the grasp frame:")
        print(f"   {'history':14s} {'H':>3s} " + "".join(f"{m:>26s}" for m in g["methods"]))
        for pert, by_h in g["table"].items():
            for h, by_m in by_h.items():
                print(f"   {pert:14s} {h:>3s} " + "".join(
                    f"{by_m[m]['surf_mm']:>18.1f} / {by_m[m]['reach']:4.2f}" for m in g["methods"]))
        for m, bins in (g.get("static") or {}).items():
            print(f"   static hold ({m}), predicted step mm: " + ", ".join(f"{k}: {v:.2f}" for k, v in bins.items()))
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        perts = sorted({p for _, ev, _ in rows for p in (ev.get("guidance") or {}).get("table", {})})
        fig, axes = plt.subplots(1, max(1, len(perts)), figsize=(3.6 * max(1, len(perts)), 3.4), sharey=True)
        axes = [axes] if len(perts) <= 1 else list(axes)
        for ax, pert in zip(axes, perts):
            for name, ev, _ in rows:
                t = ((ev.get("guidance") or {}).get("table") or {}).get(pert)
                if t:
                    hs = list(t)
                    ax.plot([int(h) for h in hs], [t[h]["model"]["surf_mm"] for h in hs], "o-", label=name[9:])
            ax.set_title(pert)
            ax.set_xlabel("closed-loop steps H before the grasp")
        axes[0].set_ylabel("fingertip-to-object at grasp (mm)")
        axes[-1].legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(args.png, dpi=100)
        print(f"figure -> {args.png}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
