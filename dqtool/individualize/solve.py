"""The fit's correcting rounds: a damped quasi-Newton step on every solved factor at once, in log space.

The unknowns ``x`` are the logs of the solved factors (a radial factor per girth, a segment factor per extent, the
global ``k`` for the stature); the misses ``m`` the logs of achieved / target.  Each round steps by
``B dx = -m``, where ``B`` estimates the Jacobian ``dm/dx``:

- ``B`` starts as the girths' coupling (:func:`.coupling.radial_shares`, each row normalised: a loop that follows
  two girths' scaling half and half moves half as much with each) and the identity elsewhere;
- after each round, Schubert's sparse Broyden update corrects every row on the entries its coupling allows (its
  own, and the girths its tape loop follows), so that ``B`` reproduces the last change: on an uncoupled value this
  is the secant slope of that value alone;
- the unknowns of a coupled group have their Jacobian columns measured each round (a finite difference: one
  more re-measuring per unknown), so the group takes a Newton step; uncoupled values need none;
- a coupled group steps by damped least squares (Levenberg-Marquardt), so a direction the mesh barely
  responds to (two girths whose loops follow the same joints, set apart) gives a compromise, not a runaway;
- the step is damped: each uncoupled value moves by at most :data:`MAX_STEP` in log space, a coupled group by a
  step scaled down as a whole to that bound (so its direction, which sets the girths apart, is kept); slopes are
  held within :data:`SLOPES`.
"""

from __future__ import annotations

import numpy as np

MAX_STEP = 0.3
SLOPES = (0.05, 2.0)
REGULARISATION = 0.003
"""A coupled group's first damping: a direction in which its girths respond less than about sqrt(this) (0.055)
per unit change of their log factors is damped rather than followed."""


class CoupledSecant:
    """The state of the rounds: the Jacobian estimate, which entries it may use, and the last round.

    Args:
        initial: ``(n, n)`` float64 first estimate of ``dm/dx``.
        pattern: ``(n, n)`` bool, the entries the updates may change (the diagonal always).
    """

    def __init__(self, initial: np.ndarray, pattern: np.ndarray):
        self.initial = np.asarray(initial, dtype=np.float64)
        self.jacobian = self.initial.copy()
        self.pattern = np.asarray(pattern, dtype=bool) | np.eye(len(initial), dtype=bool)
        self.groups = _groups(self.pattern | self.pattern.T)
        self.last: tuple[np.ndarray, np.ndarray] | None = None
        self.damping: dict[int, tuple[float, float | None]] = {}  # coupled group -> (damping, its last miss)

    @property
    def coupled(self) -> np.ndarray:
        """Indices of the unknowns in a coupled group (solved with measured Jacobian columns)."""
        groups = [g for g in self.groups if len(g) > 1]
        return np.concatenate(groups) if groups else np.zeros(0, dtype=np.int64)

    def step(self, x: np.ndarray, miss: np.ndarray, columns: dict[int, np.ndarray] | None = None) -> np.ndarray:
        """The next ``x`` (``(n,)`` float64) from this round's ``x`` and ``miss``; ``columns``: Jacobian columns
        measured this round (unknown -> ``(n,)`` ``dm/dx_j``), which replace the estimate's."""
        if self.last is not None:
            self._update(x - self.last[0], miss - self.last[1])
        self.last = (x.copy(), miss.copy())
        for j, column in (columns or {}).items():
            self.jacobian[:, j] = column
        try:
            dx = np.linalg.solve(self.jacobian, -miss)
        except np.linalg.LinAlgError:
            dx = np.linalg.lstsq(self.jacobian, -miss, rcond=None)[0]
        for index, group in enumerate(self.groups):
            if len(group) > 1:
                dx[group] = self._regularised(index, group, miss, dx)
        return x + self._damped(dx)

    def _regularised(self, index: int, group: np.ndarray, miss: np.ndarray, dx: np.ndarray) -> np.ndarray:
        """A coupled group's step by damped least squares (Levenberg-Marquardt): the Newton step where the
        group's Jacobian is well conditioned; where the mesh barely sets the girths apart (a near-singular
        Jacobian), a compromise instead of a step that runs away.  The damping starts at :data:`REGULARISATION`
        and falls while the group's miss shrinks, rises while it grows."""
        size = float(np.abs(miss[group]).max())
        damping, before = self.damping.get(index, (REGULARISATION, None))
        if before is not None:
            damping = max(damping / 3.0, 1e-6) if size < before else min(damping * 4.0, 1.0)
        self.damping[index] = (damping, size)
        rest = np.setdiff1d(np.arange(len(dx)), group)
        block = self.jacobian[np.ix_(group, group)]
        residual = miss[group] + self.jacobian[np.ix_(group, rest)] @ dx[rest]
        normal = block.T @ block + damping * np.eye(len(group))
        return np.linalg.solve(normal, -block.T @ residual)

    def _update(self, dx: np.ndarray, dm: np.ndarray) -> None:
        moved = np.abs(dx) > 1e-12
        for i in range(len(dx)):
            allowed = self.pattern[i] & moved
            if not allowed.any():
                self.jacobian[i] = self.initial[i]  # nothing it follows moved: back to the first estimate
                continue
            if allowed.sum() == 1 and allowed[i]:  # its own factor alone: the secant slope, computed as such
                self.jacobian[i, i] = dm[i] / dx[i] - (self.jacobian[i] @ dx - self.jacobian[i, i] * dx[i]) / dx[i]
                continue
            scale = float(dx[allowed] @ dx[allowed])
            self.jacobian[i, allowed] += (dm[i] - self.jacobian[i] @ dx) * dx[allowed] / scale
        diagonal = np.clip(np.diag(self.jacobian), *SLOPES)
        np.fill_diagonal(self.jacobian, diagonal)

    def _damped(self, dx: np.ndarray) -> np.ndarray:
        out = dx.copy()
        for group in self.groups:
            if len(group) == 1:
                out[group] = np.clip(dx[group], -MAX_STEP, MAX_STEP)
            else:
                largest = float(np.abs(dx[group]).max())
                if largest > MAX_STEP:
                    out[group] = dx[group] * (MAX_STEP / largest)
        return out


def _groups(links: np.ndarray) -> list[np.ndarray]:
    """The connected groups of a symmetric ``(n, n)`` bool adjacency (each group's indices, increasing)."""
    label = np.arange(len(links))
    for _ in range(len(links)):
        reached = np.where(links, label[None, :], len(links)).min(axis=1)
        updated = np.minimum(label, reached)
        if np.array_equal(updated, label):
            break
        label = updated
    return [np.flatnonzero(label == value) for value in np.unique(label)]


def coupled_start(shares: np.ndarray, unknowns: int, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """``(initial, pattern)`` for ``unknowns`` factors whose first ``G`` are the girths with coupling ``shares``
    ``(G, G)``: a coupled girth's row its shares normalised to sum 1, every other row the identity (the first
    round assumes a value follows its own factor one to one); the pattern the shares above ``threshold``."""
    initial = np.eye(unknowns)
    pattern = np.eye(unknowns, dtype=bool)
    count = len(shares)
    if not count:
        return initial, pattern
    totals = shares.sum(axis=1)
    usable = totals > 0.05
    block = np.where(usable[:, None], shares / np.where(usable, totals, 1.0)[:, None], np.eye(count))
    links = (block > threshold) | np.eye(count, dtype=bool)
    alone = links.sum(axis=1) == 1
    block[alone] = np.eye(count)[alone]  # a loop that follows its own girth only: one to one, as any factor
    initial[:count, :count] = np.where(links, block, 0.0)
    initial[np.arange(count), np.arange(count)] = np.clip(np.diag(initial)[:count], *SLOPES)
    pattern[:count, :count] = links
    return initial, pattern
