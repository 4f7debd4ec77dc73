"""RunSummary: what a pipeline run did (units committed/failed/skipped, graphs per class/camera, timings)."""

from __future__ import annotations

import re
from collections import defaultdict
from dataclasses import dataclass, field

CLASS_NAMES = ("collision", "low_quality", "feasible")  # label_classes order 0, 1, 2
# the GraspNet reader's errors for a unit whose scene, camera or frame is not under the root (gtg_data.graspnet.root)
_NOT_ON_DISK = re.compile(r"scene \d+ not found on disk|camera folder '[^']*' of scene \d+ not found"
                          r"|frame \d+ of scene \d+ \S+ not found")


@dataclass(frozen=True, kw_only=True)
class RunSummary:
    store: str
    units: int  # units in the recipe
    reports: list = field(default_factory=list)  # UnitReport of every unit built or relabelled this run
    failures: dict[str, str] = field(default_factory=dict)  # unit key -> one-line error
    skipped: list[str] = field(default_factory=list)  # unit keys already committed with both hashes
    wall_s: float = 0.0
    dataset: dict = field(default_factory=dict)  # whole-store counts: {camera: [n_collision, n_low, n_feasible]}
    phases: dict[str, float] = field(default_factory=dict)  # driver wall seconds: synth, cluster start, units, ...

    @property
    def ok(self) -> bool:
        return not self.failures

    @property
    def built(self) -> list:
        return [r for r in self.reports if r.action == "built"]

    @property
    def relabelled(self) -> list:
        return [r for r in self.reports if r.action == "relabelled"]

    def stage_seconds(self) -> dict[str, float]:
        """Worker seconds per stage, summed over this run's tasks."""
        out: dict[str, float] = defaultdict(float)
        for r in self.reports:
            for k, v in r.seconds.items():
                out[k] += v
        return dict(out)

    def format(self) -> str:
        """Human-readable multi-line summary printed at the end of `gtg-data run`."""
        lines = [
            f"store: {self.store}",
            f"units: {self.units} in recipe; {len(self.built)} built, {len(self.relabelled)} relabelled, "
            f"{len(self.skipped)} skipped (already committed), {len(self.failures)} failed",
            f"graphs written this run: {sum(r.num_graphs for r in self.built)}"
            + (f"; labels rewritten for {sum(r.num_graphs for r in self.relabelled)} stored graphs"
               if self.relabelled else ""),
        ]
        if self.dataset:
            lines.append("graphs in store per camera and class (" + ", ".join(CLASS_NAMES) + "):")
            total = [0, 0, 0]
            for cam in sorted(self.dataset):
                c = self.dataset[cam]
                total = [a + b for a, b in zip(total, c)]
                lines.append(f"  {cam:10s} " + "  ".join(f"{n:9d}" for n in c) + f"  total {sum(c)}")
            lines.append(f"  {'all':10s} " + "  ".join(f"{n:9d}" for n in total) + f"  total {sum(total)}")
        secs = self.stage_seconds()
        if secs:
            lines.append("worker seconds per stage: " + ", ".join(f"{k} {v:.1f}" for k, v in secs.items()))
        if self.phases:
            lines.append("driver seconds: " + ", ".join(f"{k} {v:.1f}" for k, v in self.phases.items()))
        done = len(self.reports)
        rate = 60.0 * done / self.wall_s if self.wall_s > 0 and done else 0.0
        lines.append(f"wall time: {self.wall_s:.1f} s ({rate:.1f} units/min)")
        if self.failures:
            lines.append("failed units:")
            lines.extend(f"  {k}: {v}" for k, v in sorted(self.failures.items()))
            absent = sum(1 for v in self.failures.values() if _NOT_ON_DISK.search(v))
            if absent:
                lines.append(f"hint: {absent} of the {len(self.failures)} failed units are not on disk under the root "
                             "(their scene, camera or frame folder is missing). To run the part of the recipe the root "
                             "holds, pass --scenes/--cameras/--frames (e.g. --scenes 0 --cameras kinect --frames 0-1); "
                             "`gtg-data info ROOT` lists what a root holds.")
        return "\n".join(lines)
