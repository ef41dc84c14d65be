"""The results report of a sweep (success curves, the final-success table, failed runs):

    python -m trackrl.report outputs/multirun/paper_baselines/<stamp> [--out DIR] [--last FRACTION]

What it reads and writes: :mod:`runners.report`.
"""

from __future__ import annotations

import argparse
import sys

from runners.report import write_report
from trackrl_core.errors import TrackrlError
from trackrl_core.preempt import interruptible


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m trackrl.report",
                                description="success curves, final-success table and failed runs of a sweep")
    p.add_argument("sweep", help="sweep folder (Hydra multirun dir) holding run folders with run.mcap")
    p.add_argument("--out", default=None, help="output folder (default <sweep>/report)")
    p.add_argument("--last", type=float, default=0.1, help="fraction of final iterations averaged (default 0.1)")
    args = p.parse_args(argv)
    try:
        with interruptible():
            rep = write_report(args.sweep, args.out, args.last)
    except TrackrlError as e:
        print(f"trackrl.report: error: {e}", file=sys.stderr)
        return 2
    print(rep.table)
    print(f"\n{len(rep.runs)} runs, {len(rep.failed)} failed/incomplete")
    for f in rep.failed:
        print(f"  FAILED {f.run_dir}: {f.reason}")
    print(f"[trackrl] {rep.markdown}\n[trackrl] {rep.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
