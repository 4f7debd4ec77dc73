"""The three GtG 2.0 label classes and their fixed scores (paper, section sub:m4).

score -1.0: collision (or empty: no object between the jaws); score -0.5: collision-free but not force
closure within mu <= mu_max; score in [0, 1]: feasible, 1 at the smallest friction, falling linearly to 0
at mu_max.
"""

CLASS_COLLISION = 0
CLASS_LOW_QUALITY = 1
CLASS_FEASIBLE = 2
CLASS_NAMES = {CLASS_COLLISION: "collision", CLASS_LOW_QUALITY: "low_quality", CLASS_FEASIBLE: "feasible"}

SCORE_COLLISION = -1.0
SCORE_LOW_QUALITY = -0.5


def class_of_score(score):
    """Class codes of an array of scores (works on numpy arrays and scalars)."""
    import numpy as np

    s = np.asarray(score)
    out = np.full(s.shape, CLASS_FEASIBLE, dtype=np.int8)
    out[s < -0.75] = CLASS_COLLISION
    out[(s >= -0.75) & (s < -0.25)] = CLASS_LOW_QUALITY
    return out
