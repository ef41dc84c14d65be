"""The results report of a sweep: success-rate curves, the final-success table, failed runs.

    python -m trackrl.report outputs/multirun/paper_baselines/<stamp> [--out DIR] [--last FRACTION]
    write_report(sweep, out=None, last=0.1) -> Report          # the same, from Python

Reads every run under the folder — a run is a folder holding ``run.mcap`` (stage ``run``, schema
:mod:`runners.run_artifact`) or a Hydra job folder (``.hydra/``) that should hold one — and writes,
into ``<folder>/report/`` unless ``--out``:

``success.png``  success rate vs agent steps (env transitions, all worlds), one panel per
                 (task, robot), one line per method: mean over seeds, shaded ± std over seeds.
``report.md``    the final success per method x (task, robot) as "mean ± std (n=seeds)" — the
                 supplement's "Approach | Success Rate" table, one column per (task, robot) —, the
                 runs that failed or are incomplete with the reason, and every run read.
``summary.json`` the same numbers, machine-readable.

Definitions. A run's success at an iteration is ``success_rate`` of its ``/train/iteration``
message (the env's ``Episode/success``: the fraction of episodes that ended in that iteration which
succeeded; null when none ended). Curves over seeds are aligned by iteration; null is skipped.
Final success = the mean of the non-null values of the last ``--last`` fraction of iterations (default
0.1, at least one), or the evaluation rollout's success if training never ended an episode there.
std over seeds is the population std (ddof 0). The method of a run is ``reward.method`` of its config
(every reward preset names it; runs written before that key existed are told by their terms).
A partial sweep is fine: missing runs are listed, not fatal.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trackrl_core import atomic
from trackrl_core.errors import ArtifactError, DataError
from trackrl_core.validation import check_output_folder

METHOD_ORDER = ["ours", "dense", "task", "amp", "dapg", "amp_dense", "dapg_dense"]
METHOD_LABEL = {"ours": "Ours (r_track + λ·r_task)", "dense": "PPO-DenseReward", "task": "PPO-TaskReward",
                "amp": "AMP", "dapg": "DAPG", "amp_dense": "AMP with dense reward",
                "dapg_dense": "DAPG with dense reward"}


@dataclass
class Run:
    run_dir: Path
    task: str
    robot: str
    method: str
    seed: int
    steps: np.ndarray            # agent steps per iteration
    success: np.ndarray          # success rate per iteration (NaN: no episode ended)
    final: float                 # NaN when unknown
    iterations: int


@dataclass
class Failed:
    run_dir: Path
    reason: str


@dataclass
class Report:
    runs: list[Run]
    failed: list[Failed]
    table: str
    png: Path
    markdown: Path
    summary: Path
    groups: dict = field(default_factory=dict)


def method_of(config: dict) -> str:
    """``reward.method`` of the run's config (every conf/reward preset names its method)."""
    reward = config.get("reward") or {}
    if reward.get("method"):
        return str(reward["method"])
    return _method_before_the_key(config)


def _method_before_the_key(config: dict) -> str:
    """The method of a run.mcap written before the ours/dense/task presets carried ``method``: ours
    when the reward has the tracking term, else dense/task by which of the task's term sets it uses."""
    from runners.saved_config import OLD_TRACKING_TERM   # such a run predates the Π_h command too

    reward, task = config.get("reward") or {}, config.get("task") or {}
    terms = {**(reward.get("task_terms") or {}), **(reward.get("terms") or {})}
    if any(isinstance(t, dict) and t.get("func") == OLD_TRACKING_TERM for t in terms.values()):
        return "ours"
    if reward.get("task_terms") == task.get("dense_terms"):
        return "dense"
    if reward.get("task_terms") == task.get("task_terms"):
        return "task"
    return "custom"


FAILED = ".trackrl.failed"   # a sweep job's refusal (runners.launch.sweep_job writes it)


def find_runs(sweep: Path) -> list[Path]:
    """Run folders under ``sweep``: those holding run.mcap, Hydra job folders (``.hydra/``) and sweep
    jobs that were refused (:data:`FAILED`). Symlinked folders are followed (a sweep assembled from
    runs kept elsewhere), each real folder once."""
    found, seen = set(), set()
    for here, dirs, files in os.walk(sweep, followlinks=True):
        real = os.path.realpath(here)
        if real in seen:          # a link back up the tree, or two links to one run
            dirs[:] = []
            continue
        seen.add(real)
        folder = Path(here)
        if "run.mcap" in files or FAILED in files or (folder / ".hydra" / "config.yaml").is_file():
            found.add(folder)
        dirs[:] = [d for d in dirs if d != ".hydra"]
    return sorted(found, key=lambda p: str(p))


def _why_missing(run_dir: Path) -> str:
    if (run_dir / FAILED).is_file():
        try:
            return "refused: " + str(json.loads((run_dir / FAILED).read_text())["error"])
        except (OSError, ValueError, KeyError, TypeError):
            return f"refused ({FAILED} unreadable)"
    ckpts = sorted(run_dir.glob("model_*.pt"), key=lambda p: int(p.stem.split("_")[1]))
    why = "no run.mcap"
    why += f" ({len(ckpts)} checkpoints, last {ckpts[-1].name}: interrupted or still running)" if ckpts else \
        " (no checkpoint: failed before training or not started)"
    for log in sorted(run_dir.glob("*.log")):
        lines = [ln.strip() for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        errors = [ln for ln in lines if "error" in ln.lower()]
        if errors:
            why += f"; {log.name}: {errors[-1][-300:]}"
    return why


def load_run(run_dir: Path, last: float = 0.1) -> Run | Failed:
    from trackrl_core.artifacts import Artifact
    from runners.run_artifact import ITERATION_TOPIC, SCHEMA_VERSION, STAGE

    path = run_dir / "run.mcap"
    if not path.exists():
        return Failed(run_dir, _why_missing(run_dir))
    try:
        art = Artifact(path, stage=STAGE, schema_version=SCHEMA_VERSION)
        rows = list(art.messages(ITERATION_TOPIC))
        evals = list(art.messages("/eval/summary"))
    except ArtifactError as e:
        return Failed(run_dir, str(e))
    config = art.meta.config or {}
    if not rows:
        return Failed(run_dir, f"{path}: no {ITERATION_TOPIC} messages (0 iterations trained)")
    rows.sort(key=lambda r: r["iteration"])
    steps = np.array([r.get("agent_steps", 0) for r in rows], dtype=np.float64)
    succ = np.array([np.nan if r.get("success_rate") is None else float(r["success_rate"]) for r in rows])
    k = max(1, int(math.ceil(last * len(rows))))
    tail = succ[-k:]
    if np.isfinite(tail).any():
        final = float(np.nanmean(tail))
    else:
        ev = evals[0].get("success_rate") if evals else None
        final = float(ev) if ev is not None else float("nan")
    return Run(run_dir=run_dir, task=str((config.get("task") or {}).get("name", "?")),
               robot=str((config.get("robot") or {}).get("name", "?")), method=method_of(config),
               seed=int(config.get("seed", 0)), steps=steps, success=succ, final=final, iterations=len(rows))


def _order(methods) -> list[str]:
    return sorted(set(methods), key=lambda m: (METHOD_ORDER.index(m) if m in METHOD_ORDER else 99, m))


def _mean_std(values) -> tuple[float, float, int]:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=np.float64)
    if len(v) == 0:
        return float("nan"), float("nan"), 0
    return float(v.mean()), float(v.std()), len(v)


def curves(runs: list[Run]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean agent steps, mean and std success per iteration over the runs (seeds)."""
    n = max(len(r.success) for r in runs)
    succ = np.full((len(runs), n), np.nan)
    steps = np.full((len(runs), n), np.nan)
    for i, r in enumerate(runs):
        succ[i, :len(r.success)], steps[i, :len(r.steps)] = r.success, r.steps
    with warnings.catch_warnings():  # all-NaN columns (no episode ended yet in any seed) stay NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(steps, 0), np.nanmean(succ, 0), np.nanstd(succ, 0)


def group(runs: list[Run]) -> dict[tuple[str, str], dict[str, list[Run]]]:
    out: dict[tuple[str, str], dict[str, list[Run]]] = {}
    for r in runs:
        out.setdefault((r.task, r.robot), {}).setdefault(r.method, []).append(r)
    return dict(sorted(out.items()))


def plot(groups: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = max(1, len(groups))
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 3.6), squeeze=False)
    for ax, ((task, robot), methods) in zip(axes[0], groups.items()):
        for m in _order(methods):
            x, mu, sd = curves(methods[m])
            ok = np.isfinite(x) & np.isfinite(mu)
            label = f"{METHOD_LABEL.get(m, m)} (n={len(methods[m])})"
            ax.plot(x[ok], mu[ok], label=label, marker="o" if ok.sum() < 5 else None, ms=3)
            ax.fill_between(x[ok], (mu - sd)[ok], (mu + sd)[ok], alpha=0.2)
        ax.set_title(f"{task} · {robot}")
        ax.set_xlabel("agent steps")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("success rate")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic.save_figure(fig, path, dpi=120)
    plt.close(fig)
    return path


def _finite(obj):
    """NaN -> null, recursively (JSON has no NaN)."""
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    return None if isinstance(obj, float) and not math.isfinite(obj) else obj


def _cell(values) -> str:
    mu, sd, n = _mean_std(values)
    return "n/a" if n == 0 else f"{mu:.3f} ± {sd:.3f} (n={n})"


def table(groups: dict) -> str:
    cols = list(groups)
    methods = _order(m for g in groups.values() for m in g)
    head = "| **Approach** | " + " | ".join(f"**Success Rate** {t} · {r}" for t, r in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for m in methods:
        cells = [_cell([r.final for r in groups[c].get(m, [])]) if m in groups[c] else "–" for c in cols]
        lines.append(f"| {METHOD_LABEL.get(m, m)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_report(sweep: str | Path, out: str | Path | None = None, last: float = 0.1) -> Report:
    sweep = Path(sweep)
    if not sweep.is_dir():
        raise DataError(f"{sweep}: not a folder (give the sweep folder, e.g. outputs/multirun/paper_baselines/<stamp>)")
    if not 0.0 < last <= 1.0:
        raise DataError(f"--last {last}: expected a fraction in (0, 1]")
    out = check_output_folder(out, "--out") if out else sweep / "report"   # before reading any run
    dirs = [d for d in find_runs(sweep) if out not in d.parents and d != out]
    rel = lambda p: str(p.relative_to(sweep)) if sweep in p.parents else str(p)
    if not dirs:
        raise DataError(f"{sweep}: no runs found (expected Hydra job folders with run.mcap, e.g. from "
                        f"`python -m trackrl.run -m +experiment=paper_baselines`)")
    loaded = [load_run(d, last) for d in dirs]
    runs = [r for r in loaded if isinstance(r, Run)]
    failed = [r for r in loaded if isinstance(r, Failed)]
    groups = group(runs)
    out.mkdir(parents=True, exist_ok=True)
    png = plot(groups, out / "success.png")
    tab = table(groups) if groups else "(no finished runs)"
    md = [f"# Results: {sweep}", "", f"{len(runs)} finished runs, {len(failed)} failed or incomplete.", "",
          "## Final success rate", "",
          f"Mean ± std over seeds of each run's mean success over its last {100 * last:g}% of iterations.", "",
          tab, "", "![success](success.png)", "", "## Failed or incomplete runs", ""]
    md += [f"- `{rel(f.run_dir)}`: {f.reason}" for f in failed] or ["(none)"]
    md += ["", "## Runs", "", "| run | task | robot | method | seed | iterations | agent steps | final success |",
           "|---|---|---|---|---|---|---|---|"]
    md += [f"| `{rel(r.run_dir)}` | {r.task} | {r.robot} | {r.method} | {r.seed} | {r.iterations} | "
           f"{int(r.steps[-1])} | {'n/a' if not np.isfinite(r.final) else f'{r.final:.3f}'} |" for r in runs]
    markdown = out / "report.md"
    atomic.write_text(markdown, "\n".join(md) + "\n")
    summ = {"sweep": str(sweep), "last": last,
            "table": {f"{t}/{rb}": {m: dict(zip(("mean", "std", "n"), _mean_std([r.final for r in rs])))
                                    for m, rs in g.items()} for (t, rb), g in groups.items()},
            "runs": [{"run": rel(r.run_dir), "task": r.task, "robot": r.robot, "method": r.method, "seed": r.seed,
                      "iterations": r.iterations, "final": r.final} for r in runs],
            "failed": [{"run": rel(f.run_dir), "reason": f.reason} for f in failed]}
    summary = out / "summary.json"
    atomic.write_text(summary, json.dumps(_finite(summ), indent=1))
    return Report(runs=runs, failed=failed, table=tab, png=png, markdown=markdown, summary=summary, groups=groups)
