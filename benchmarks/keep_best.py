"""Keep each run's policy in models/<task>-<robot>-<reward>/ when it beats the one kept there.

    python benchmarks/keep_best.py RUN_DIR [RUN_DIR ...] [--models models] [--note "H100, 2026-12-18, ..."]

(runners/best_model.py: what is kept, how runs are scored.) Continue a kept model on a GPU with
``cp -r models/<name> <run folder> && python -m trackrl.run hydra.run.dir=<run folder> resume=true ...``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from runners.best_model import keep_best  # noqa: E402
from trackrl_core.errors import TrackrlError  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+")
    p.add_argument("--models", default="models")
    p.add_argument("--predictor", default=None, help="reward=ours: the run's predictor.mcap, kept beside it")
    p.add_argument("--note", default="", help="where and how the run was trained (card, date, command)")
    args = p.parse_args(argv)
    bad = 0
    for run in args.runs:
        try:
            print(keep_best(run, args.models, args.note, args.predictor)[2])
        except TrackrlError as e:
            print(f"error: {e}")
            bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
