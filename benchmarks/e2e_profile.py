"""``--profile`` of ``benchmarks/e2e_speed.py``: one more iteration under torch.profiler, every op's
own device time (its kernels; CPU time on a CPU device) charged to the innermost part of the iteration
(``e2e::<part>`` scopes that the benchmark's timers open around Π_h, the policy, the update, ...):
which kernels a part's time goes to, e.g. what to fuse next in Π_h or in the update."""

from __future__ import annotations

from collections import defaultdict

import torch
from torch.profiler import ProfilerActivity, profile

SCOPE = "e2e::"


class IterationProfile:
    def __init__(self, device: str) -> None:
        self.cuda = device.startswith("cuda")
        acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if self.cuda else [])
        self.prof = profile(activities=acts)
        self.running, self.error = False, None

    # a profiler that fails (no CUPTI, ...) must not cost the variant its figures: its error is the result
    def start(self) -> None:
        try:
            self.prof.__enter__()
            self.running = True
        except Exception as e:  # noqa: BLE001
            self.error = f"{type(e).__name__}: {e}"

    def stop(self, top: int = 8) -> dict:
        """{part: {"ms": own time of its ops, "top": [[op, ms, calls], ...]}}, largest parts first."""
        if not self.running:
            return {"error": {"ms": 0.0, "top": [], "why": self.error}} if self.error else {}
        self.running = False
        try:
            if self.cuda:
                torch.cuda.synchronize()
            self.prof.__exit__(None, None, None)
            return self._parts(top)
        except Exception as e:  # noqa: BLE001
            return {"error": {"ms": 0.0, "top": [], "why": f"{type(e).__name__}: {e}"}}

    def _parts(self, top: int) -> dict:
        attr = "self_device_time_total" if self.cuda else "self_cpu_time_total"
        ms, calls = defaultdict(float), defaultdict(int)
        for e in self.prof.events():
            t = float(getattr(e, attr, 0.0) or 0.0) / 1e3
            if t <= 0.0 or e.name.startswith(SCOPE):
                continue
            part, p = "other", e.cpu_parent
            while p is not None:
                if p.name.startswith(SCOPE):
                    part = p.name[len(SCOPE):]
                    break
                p = p.cpu_parent
            ms[(part, e.name)] += t
            calls[(part, e.name)] += 1
        parts: dict[str, dict] = {}
        for (part, name), t in sorted(ms.items(), key=lambda kv: -kv[1]):
            entry = parts.setdefault(part, {"ms": 0.0, "top": []})
            entry["ms"] += t
            if len(entry["top"]) < top:
                entry["top"].append([name[:90], round(t, 3), calls[(part, name)]])
        return dict(sorted(parts.items(), key=lambda kv: -kv[1]["ms"]))


def print_profile(parts: dict) -> None:
    for part, entry in parts.items():
        if "why" in entry:
            print(f"   profile failed: {entry['why']}")
            continue
        print(f"   profile {part}: {entry['ms']:.1f} ms of own op time")
        for name, t, n in entry["top"]:
            print(f"      {t:9.2f} ms {n:6d}x  {name}")
