"""Π_h guidance of several predictor artifacts side by side (predictor/guidance.py).

    python benchmarks/predictor_guidance.py outputs/artifacts/predictor/*/predictor.mcap [--png out.png]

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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("artifacts", nargs="+")
    p.add_argument("--png", default=None)
    args = p.parse_args(argv)
    rows = [load(a) for a in args.artifacts]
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
