"""The one unit planner: scene x camera x frame -> UnitSpecs in canonical order, with one policy for frames
that are not on disk.

`enumerate_units` is the combination alone (the pipeline plans from its recipe this way: its load stage
is pluggable and may read a remote root, so a missing frame fails its own unit there and is recorded in the
store like any failure). `plan_units` checks the combination against a GraspNet root first: a scene or
camera that is absent is always an error (GraspNetFormatError / ValueError naming it); a frame that is not
on disk is, by `missing`, an error naming the scene, camera and frames ("error", what simulate, mismatch
and evaluate use: the user named frames that do not exist) or left out and reported in `UnitPlan.missing`
with a warning ("skip").
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

from gtg_data.store.format.layout import UnitSpec

log = logging.getLogger(__name__)

MISSING_POLICIES = ("error", "skip")


@dataclass(frozen=True, kw_only=True)
class UnitPlan:
    """The units to work on (canonical order) and the requested ones whose frame is not on disk ("skip")."""

    units: tuple[UnitSpec, ...]
    missing: tuple[UnitSpec, ...] = ()


def enumerate_units(scenes: Iterable[int], cameras: Iterable[str], frames: Iterable[int]) -> list[UnitSpec]:
    """Every (scene, camera, frame) combination once, in canonical order (sorted by scene, camera, frame)."""
    return sorted({UnitSpec(int(s), str(c), int(f)) for s in scenes for c in cameras for f in frames})


def plan_units(root, *, scenes: Iterable[int] | None = None, cameras: Iterable[str] = ("kinect",),
               frames: Iterable[int] | None = None, missing: str = "error") -> UnitPlan:
    """The units of `root` (a path, URL or GraspNetRoot) for these scenes, cameras and frames.

    scenes None: every scene on disk; frames None: every frame on disk of each scene's camera. A frame
    not on disk: `missing="error"` raises a ValueError naming scene, camera and the frames; "skip" leaves
    it out and lists it in the plan's `missing`.
    """
    from gtg_data.graspnet import GraspNetRoot

    if missing not in MISSING_POLICIES:
        raise ValueError(f"missing must be one of {MISSING_POLICIES}, got {missing!r}")
    gn = root if isinstance(root, GraspNetRoot) else GraspNetRoot(root)
    scene_ids = sorted({int(s) for s in (gn.scene_ids if scenes is None else scenes)})
    wanted = None if frames is None else sorted({int(f) for f in frames})
    units: list[UnitSpec] = []
    absent: list[UnitSpec] = []
    for s in scene_ids:
        scene = gn.scene(s)
        for cam_name in sorted(set(cameras)):
            available = {int(f) for f in scene.camera(cam_name).frame_ids}
            ids = sorted(available) if wanted is None else wanted
            lost = [f for f in ids if f not in available]
            if lost and missing == "error":
                raise ValueError(f"scene {s} camera {cam_name}: frame(s) {lost} not on disk "
                                 f"(has {len(available)} frames)")
            if lost:
                log.warning("scene %d camera %s: frame(s) %s not on disk, left out", s, cam_name, lost)
            units += [UnitSpec(s, cam_name, f) for f in ids if f in available]
            absent += [UnitSpec(s, cam_name, f) for f in lost]
    return UnitPlan(units=tuple(sorted(units)), missing=tuple(sorted(absent)))
