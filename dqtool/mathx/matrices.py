"""When a transform counts as singular: one test for the readers (which refuse such inverse binds) and the rules
(which report them)."""

from __future__ import annotations

import numpy as np

SINGULAR_DETERMINANT = 1e-12
"""A 3x3 linear part whose determinant is below this times its largest entry cubed counts as singular."""


def singular_transforms(matrices: np.ndarray) -> np.ndarray:
    """Which transforms are not invertible in practice, whatever their scale.

    The test is on the 3x3 linear part ``L``: ``|det L| <= SINGULAR_DETERMINANT * max|L_ij|³`` (zero, flattened
    or NaN).  Relative to the part's own scale, so a millimetre rig is as invertible as a metre one; the
    translation plays no part, so a joint far from the origin is too.

    Args:
        matrices: ``(..., 4, 4)`` transforms or ``(..., 3, 3)`` linear parts.

    Returns:
        ``(...)`` bool.
    """
    linear = np.asarray(matrices, dtype=np.float64)[..., :3, :3]
    largest = np.abs(linear).max(axis=(-2, -1), initial=0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        regular = np.abs(np.linalg.det(linear)) > SINGULAR_DETERMINANT * largest**3
    return ~regular | (largest == 0)
