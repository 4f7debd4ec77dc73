"""The two GraspNet-1Billion cameras (graspnet.md §a.1), defined once, and the one camera-default rule of
the CLI verbs.

Their order is canonical: units sort by it and a store's camera code is the position (0 kinect, 1 realsense).
A top-level module so the store and the CLI can use it without importing the GraspNet reader.
"""

from __future__ import annotations

from pathlib import Path

CAMERAS = ("kinect", "realsense")

CAMERA_HELP = "kinect or realsense (default: the root's only camera; required when it holds both)"


def root_cameras(root, scenes=None) -> tuple[str, ...]:
    """Cameras with a folder in any of the root's scenes (or of `scenes`), in canonical order."""
    base = Path(getattr(root, "path", root)) / "scenes"
    if scenes is None:
        folders = [p for p in base.iterdir() if p.is_dir() and p.name.startswith("scene_")] if base.is_dir() else []
    else:
        folders = [base / f"scene_{int(s):04d}" for s in scenes]
    return tuple(c for c in CAMERAS if any((f / c).is_dir() for f in folders))


def resolve_cameras(camera: str | None, root=None, *, scenes=None, many: bool = True,
                    flag: str = "--camera") -> tuple[str, ...]:
    """The cameras a verb works on: those named (comma-separated when `many`), else the root's only camera.

    The rule of every verb taking --camera: with no --camera, a root (or the given scenes of it) holding one
    camera's frames uses that camera; one holding both needs --camera. ValueError naming the flag otherwise.
    """
    if camera:
        names = tuple(c.strip() for c in str(camera).split(",") if c.strip()) if many else (str(camera).strip(),)
        bad = [c for c in names if c not in CAMERAS]
        if bad or not names:
            raise ValueError(f"{flag} {camera!r}: expected {' or '.join(CAMERAS)}"
                             + (" (comma-separated for both)" if many else ""))
        return tuple(dict.fromkeys(names))
    if root is None:
        raise ValueError(f"{flag} is required here (kinect or realsense)")
    where = f"{getattr(root, 'path', root)}" + (f" scenes {list(scenes)}" if scenes is not None else "")
    have = root_cameras(root, scenes)
    if not have:
        raise ValueError(f"{where}: no camera folder (kinect/ or realsense/) found; is this a GraspNet root?")
    if len(have) > 1:
        both = ",".join(have)
        raise ValueError(f"{flag} is needed: {where} holds frames of {' and '.join(have)}; pass {flag} "
                         + (f"{have[0]}, {flag} {have[1]} or {flag} {both}" if many else f"{have[0]} or {flag} {have[1]}"))
    return have


def resolve_camera(camera: str | None, root=None, *, scenes=None, flag: str = "--camera") -> str:
    """One camera: the one named, else the root's only camera (resolve_cameras with many=False)."""
    return resolve_cameras(camera, root, scenes=scenes, many=False, flag=flag)[0]


__all__ = ["CAMERAS", "CAMERA_HELP", "root_cameras", "resolve_camera", "resolve_cameras"]
