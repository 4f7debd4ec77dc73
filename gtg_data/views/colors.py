"""The fixed colour maps of the inspection views (MCAP and gallery), RGBA in [0, 1].

They are fixed, not data-dependent, so a colour means the same in every file (docs/inspection.md lists them).
"""

from __future__ import annotations

import numpy as np

from gtg_data.label_classes import CLASS_COLLISION, CLASS_FEASIBLE, CLASS_LOW_QUALITY

GRASP_ALPHA = 0.6
# label class -> colour
CLASS_COLORS: dict[int, tuple[float, float, float, float]] = {
    CLASS_COLLISION: (0.90, 0.12, 0.12, GRASP_ALPHA),  # red
    CLASS_LOW_QUALITY: (1.00, 0.60, 0.00, GRASP_ALPHA),  # orange
    CLASS_FEASIBLE: (0.10, 0.75, 0.25, GRASP_ALPHA),  # green
}
UNKNOWN_COLOR = (0.50, 0.50, 0.50, GRASP_ALPHA)  # a class code outside 0..2

# score colour map (`--color score`): feasible scores 0..1 on a fixed 5-stop ramp (viridis stops);
# the fixed scores -0.5 and -1 keep their class colours.
SCORE_STOPS = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
SCORE_RAMP = np.array([
    [0.267, 0.005, 0.329],  # 0.00 dark purple
    [0.229, 0.322, 0.546],  # 0.25 blue
    [0.128, 0.567, 0.551],  # 0.50 teal
    [0.369, 0.789, 0.383],  # 0.75 green
    [0.993, 0.906, 0.144],  # 1.00 yellow
])

# confusion cells of the mismatch analysis: (originally valid, recomputed class) -> colour
MISMATCH_CELLS: dict[tuple[bool, int], tuple[str, tuple[float, float, float, float]]] = {
    (True, CLASS_COLLISION): ("valid->collision", (0.90, 0.12, 0.12, GRASP_ALPHA)),  # red: mismatch
    (True, CLASS_LOW_QUALITY): ("valid->low_quality", (1.00, 0.60, 0.00, GRASP_ALPHA)),  # orange: mismatch
    (False, CLASS_FEASIBLE): ("invalid->feasible", (0.55, 0.20, 0.85, GRASP_ALPHA)),  # purple: mismatch (not the
    # blue of the points between the jaws)
    (True, CLASS_FEASIBLE): ("valid->feasible", (0.10, 0.75, 0.25, GRASP_ALPHA)),  # green: agree
    (False, CLASS_COLLISION): ("invalid->collision", (0.05, 0.05, 0.05, GRASP_ALPHA)),  # black: agree (not grey
    # on the grey points around)
    (False, CLASS_LOW_QUALITY): ("invalid->low_quality", (0.70, 0.70, 0.70, GRASP_ALPHA)),  # light grey: agree
}
MISMATCH_CELL_NAMES = tuple(name for name, _ in MISMATCH_CELLS.values())
MISMATCHING_CELLS = ("valid->collision", "valid->low_quality", "invalid->feasible")
HIGHLIGHT_COLOR = (1.00, 0.00, 1.00, 0.95)  # magenta: the gripper part that collides first

# graph nodes and points in the gripper frame
NODE_COLORS = {0: (0.10, 0.45, 1.00, 1.0), 1: (0.55, 0.55, 0.55, 1.0)}  # 0 inside blue, 1 outside grey
EDGE_COLOR = (0.30, 0.30, 0.30, 0.5)
POINT_IN_BOX_COLOR = HIGHLIGHT_COLOR  # gallery: a point inside a collision box of the gripper (circled)
POINT_AROUND_COLOR = (0.72, 0.72, 0.72, 1.0)  # gallery: a scene point near the gripper, neither in a box nor between

# object models: a fixed 10-colour palette (matplotlib tab10) indexed by object id mod 10, half transparent
OBJECT_PALETTE = np.array([
    [0.122, 0.467, 0.706], [1.000, 0.498, 0.055], [0.173, 0.627, 0.173], [0.839, 0.153, 0.157],
    [0.580, 0.404, 0.741], [0.549, 0.337, 0.294], [0.890, 0.467, 0.761], [0.498, 0.498, 0.498],
    [0.737, 0.741, 0.133], [0.090, 0.745, 0.812],
])
OBJECT_ALPHA = 0.45
CLOUD_COLOR = (0.75, 0.75, 0.75, 1.0)  # the point cloud when no RGB image is at hand


def class_colors(cls) -> np.ndarray:
    """(N, 4) colours of label class codes."""
    cls = np.asarray(cls).reshape(-1)
    out = np.tile(np.asarray(UNKNOWN_COLOR), (len(cls), 1))
    for code, c in CLASS_COLORS.items():
        out[cls == code] = c
    return out


def score_colors(score) -> np.ndarray:
    """(N, 4) colours of scores: feasible scores on SCORE_RAMP, negative scores by their class."""
    from gtg_data.label_classes import class_of_score

    score = np.asarray(score, np.float64).reshape(-1)
    out = class_colors(class_of_score(score))
    ok = score >= 0
    s = np.clip(score[ok], 0.0, 1.0)
    out[ok, :3] = np.stack([np.interp(s, SCORE_STOPS, SCORE_RAMP[:, k]) for k in range(3)], axis=1)
    return out


def cell_names(orig_valid, cls) -> np.ndarray:
    """(N,) confusion-cell names ("valid->collision", ...) of original validity and recomputed class."""
    orig_valid = np.asarray(orig_valid, bool).reshape(-1)
    cls = np.asarray(cls).reshape(-1)
    out = np.full(len(cls), "", dtype=object)
    for (valid, code), (name, _) in MISMATCH_CELLS.items():
        out[(orig_valid == valid) & (cls == code)] = name
    return out


def cell_color(name: str) -> tuple[float, float, float, float]:
    for cell, c in MISMATCH_CELLS.values():
        if cell == name:
            return c
    return UNKNOWN_COLOR


def object_color(object_id: int) -> tuple[float, float, float, float]:
    r, g, b = OBJECT_PALETTE[int(object_id) % len(OBJECT_PALETTE)]
    return float(r), float(g), float(b), OBJECT_ALPHA
