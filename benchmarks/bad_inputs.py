"""Bad inputs, tried as a user would: each case runs one real command (``python -m data_pipeline``,
``python -m predictor.train``, ``python -m trackrl.run``) as a subprocess at smoke size, and
is classified from what came back:

  clear error  exit status != 0, no "Traceback", and the output names what was wrong
  handled      exit status 0, and the case's own check holds (a warning printed, a file rebuilt...)
  traceback    "Traceback" in the output
  silent       none of these: a bad value accepted, or a wrong result (e.g. a stale cache hit)

Afterwards the whole work folder is searched for half-written files (``*.tmp``): there must be none.

    python benchmarks/bad_inputs.py                 # all cases, in a temporary folder (CPU, minutes)
    python benchmarks/bad_inputs.py -k checkpoint   # the cases whose name contains a word
    python benchmarks/bad_inputs.py --keep /tmp/bad # keep the work folder
    python benchmarks/bad_inputs.py --faults        # only the faults of a run (benchmarks/fault_cases.py)

The cases are in :mod:`benchmarks.bad_input_cases` (fixtures built once: a small synthetic data set,
its stage-1/2 artifacts and one finished smoke run) and, for the faults of a run (two jobs in one
folder, Ctrl-C, a full disk, a relaunch after a refusal, quoted paths, the commands outside the
schema), :mod:`benchmarks.fault_cases`.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bad_input_cases import CASES, Case, Work, run_command  # noqa: E402
from fault_cases import FAULTS, release_holders  # noqa: E402
from heldout_cases import HELDOUT_COMMANDS, HELDOUT_FILES, HELDOUT_VALUES  # noqa: E402
from heldout_faults import HELDOUT_FAULTS  # noqa: E402

HELDOUT = HELDOUT_VALUES + HELDOUT_COMMANDS + HELDOUT_FILES + HELDOUT_FAULTS
# written by a refusal on purpose: a sweep job's refusal recorded for the report (runners/launch.py)
REFUSAL_MAY_WRITE = (".trackrl.failed",)
SEQUENCES = ("signal", "relaunch", "multirun")   # a run, then the refusal: their own `after` checks its folder

def classify(case: Case, p: subprocess.CompletedProcess, work: Work) -> tuple[str, str]:
    """(outcome, the line that shows it)."""
    out = p.stdout + p.stderr
    if "Traceback" in out:
        return "traceback", _last_line(p.stderr or p.stdout)
    if case.expect == "stopped":   # a Ctrl-C: status 130, the stop said so, and nothing lost
        named = all(s.lower() in out.lower() for s in case.names)
        ok, why = case.check(work, p) if case.check else (True, "")
        if p.returncode == case.status and named and ok:
            return "handled", why
        return "silent", f"exit {p.returncode}; " + (why if named else f"did not print {case.names}")
    if p.returncode != 0:
        line = next((ln for ln in p.stderr.splitlines() if ln.startswith("error:")), _first_line(p.stderr))
        named = all(s.lower() in out.lower() for s in case.names)
        return ("clear error" if named and case.expect in ("error", "either") else "silent"), line
    if case.expect == "error":
        return "silent", "accepted (exit 0)"
    ok, why = case.check(work, p) if case.check else (True, "")
    return ("handled" if ok else "silent"), why


def snapshot(folder: Path) -> dict:
    """Every file under ``folder`` (size, mtime) and every folder: what a refusal must leave as it was
    (a folder's own mtime is left out: a lock taken and released, a temp file removed, change it)."""
    out = {}
    for p in folder.rglob("*"):
        if p.name in REFUSAL_MAY_WRITE:
            continue
        st = p.lstat()
        out[str(p.relative_to(folder))] = "dir" if p.is_dir() and not p.is_symlink() else (st.st_size, st.st_mtime_ns)
    return out


def changed(before: dict, after: dict) -> list[str]:
    return sorted(set(before) ^ set(after) | {k for k in before.keys() & after.keys() if before[k] != after[k]})


def _first_line(text: str) -> str:
    return next((ln for ln in text.splitlines() if ln.strip()), "")


def _last_line(text: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("Set the environment")]
    return lines[-1] if lines else ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-k", default="", help="only cases whose name contains this (a|b: either)")
    ap.add_argument("--faults", action="store_true", help="only the fault section (benchmarks/fault_cases.py)")
    ap.add_argument("--heldout", action="store_true", help="only the held-out section (benchmarks/heldout_*.py)")
    ap.add_argument("--keep", default=None, help="work folder to keep (default: a temporary one)")
    args = ap.parse_args()
    folder = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="trackrl-bad-inputs-"))
    folder.mkdir(parents=True, exist_ok=True)
    work = Work(folder, run_command)
    t0 = time.time()
    work.prepare()
    print(f"fixtures ready in {time.time() - t0:.0f} s ({folder})", flush=True)
    rows, counts = [], {"clear error": 0, "handled": 0, "traceback": 0, "silent": 0}
    section = HELDOUT if args.heldout else FAULTS if args.faults else CASES + FAULTS
    refusals_changed = []
    for case in (c for c in section if any(k in c.name for k in args.k.split("|"))):
        t = time.time()
        if case.setup:
            case.setup(work)
        argv = None if case.command else work.args(case)   # (the copies its arguments name made first)
        before = snapshot(folder)
        p = case.command(work) if case.command else run_command(case.stage, argv)
        outcome, line = classify(case, p, work)
        if outcome == "clear error" and case.kind not in SEQUENCES:   # a refusal: the work folder as it was
            diff = changed(before, snapshot(folder))
            if diff:
                refusals_changed.append(case.name)
                line += f"  [the refusal changed: {diff[:4]}]"
        if case.after and outcome in ("clear error", "handled"):
            ok, why = case.after(work)
            if not ok:
                outcome, line = "silent", why
        counts[outcome] += 1
        rows.append((case.name, case.kind, outcome, time.time() - t, line))
        print(f"{case.name:<34} {case.kind:<11} {outcome:<12} {time.time() - t:5.1f}s  {line[:110]}", flush=True)
    release_holders(work)
    for mount in work.state.get("mounts", []):   # a disk-full case that failed before its own cleanup
        subprocess.run(["umount", str(mount)], capture_output=True)
    half = sorted(str(p.relative_to(folder)) for p in folder.rglob("*.tmp"))
    print("\n| case | class | outcome |\n|---|---|---|")
    for name, kind, outcome, _s, _line in rows:
        print(f"| {name} | {kind} | {outcome} |")
    total = sum(counts.values())
    print(f"\n{total} bad inputs: " + ", ".join(f"{v} {k}" for k, v in counts.items())
          + f"; half-written files left: {len(half)} {half[:5]}; refusals that changed the work folder: "
          + f"{len(refusals_changed)} {refusals_changed[:5]}; {time.time() - t0:.0f} s in all")
    sys.exit(0 if counts["traceback"] == counts["silent"] == 0 and not half and not refusals_changed else 1)


if __name__ == "__main__":
    main()
