"""The glTF reader's checks on decoded values: what must be finite (and within MAX_MAGNITUDE), increasing,
invertible or unit-able.

Each check is vectorised over the rows of one array and refuses in one :class:`~dqtool.errors.InputError` line
naming the object, the first offending row and how many there are.  The one repair, normalising a rotation that is
not of unit length, is said once per kind of object in :class:`Repairs`, which the reader turns into warning lines.

``leave_to_rules`` (a lenient read, ``validate``): what one of validate's rules reports on the model itself (a
negative or missing weight: DQ007 and DQ004; a singular or non-finite inverse bind matrix: DQ011) is let through
rather than refused, so that the rule's finding says it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dqtool.errors import InputError
from dqtool.mathx.matrices import singular_transforms
from dqtool.model import MAX_MAGNITUDE

NODE_UNIT_TOLERANCE = 5e-5
"""How far a node rotation's length may be from 1 before it is normalised (the Khronos validator's tolerance)."""
KEY_UNIT_TOLERANCE = 1e-3
"""The same for rotation keys, which the validator does not check: exported keys are often off by a few 1e-4
(SimpleSkin's by 2.3e-4), and interpolation normalises them anyway."""


class Repairs:
    """The repairs of one read, counted per kind, each kind one warning line (its first object named)."""

    def __init__(self, path: Path):
        self.path = path
        self.found: dict[str, list] = {}

    def note(self, kind: str, first: str, count: int) -> None:
        """``count`` repairs of ``kind`` (``"rotations normalised"``), ``first`` naming the first one."""
        entry = self.found.setdefault(kind, [first, 0])
        entry[1] += count

    def lines(self) -> list[str]:
        return [f"{self.path}: {count} {kind} (first: {first})" for kind, (first, count) in self.found.items()]


def first_bad_row(bad: np.ndarray) -> tuple[int, int]:
    """``(R,)`` or ``(R, C)`` bool -> (first row with a True, rows with a True)."""
    rows = bad if bad.ndim == 1 else bad.any(axis=tuple(range(1, bad.ndim)))
    return int(np.argmax(rows)), int(np.count_nonzero(rows))


def require_finite(
    values: np.ndarray, what: str, row_name: str, path: Path, limit: float | None = MAX_MAGNITUDE
) -> None:
    """Refuse ``values`` ``(R, ...)`` float with a NaN or infinity, or (unless ``limit`` is None) a magnitude above
    ``limit``, naming the first bad row (``vertex 12``).

    Args:
        what: the object (``mesh 0 primitive 0: NORMAL accessor 3``), the start of the message.
        row_name: what a row is (``vertex``, ``key``).
    """
    if values.dtype.kind != "f" or values.size == 0 or _within(values, limit):
        return
    finite = np.isfinite(values)
    if not finite.all():
        first, count = first_bad_row(~finite)
        more = f" and {count - 1} more" if count > 1 else ""
        raise InputError(f"{what} has a non-finite value at {row_name} {first}{more} (NaN or infinity)", str(path))
    first, count = first_bad_row(np.abs(values) > limit)
    more = f" and {count - 1} more" if count > 1 else ""
    largest = values[first].reshape(-1)[np.argmax(np.abs(values[first]).reshape(-1))]
    raise InputError(
        f"{what} has the value {largest:g} at {row_name} {first}{more}, beyond the {limit:g} "
        "dqtool computes with (its squares and products would overflow)",
        str(path),
    )


def _within(values: np.ndarray, limit: float | None) -> bool:
    """All finite and, with a limit, of magnitude at most ``limit`` (NaN fails every comparison)."""
    if limit is None:
        return bool(np.isfinite(values.sum()) or np.isfinite(values).all())  # a sum is finite if every value is
    return bool(values.min() >= -limit and values.max() <= limit)


def _rows(count: int, row_name: str) -> str:
    plural = "vertices" if row_name == "vertex" else f"{row_name}s"
    return f"1 {row_name}" if count == 1 else f"{count} {plural}"


def unit_rotations(
    q: np.ndarray, row_label: Callable[[int], str], repairs: Repairs, path: Path, tolerance: float = NODE_UNIT_TOLERANCE
) -> np.ndarray:
    """Quaternions ``(R, 4)`` float64 made unit length; a zero or non-finite one is refused.

    Args:
        row_label: the object of row ``i`` for a message (``node 3 'hip'``, ``animation 0 sampler 2 key 5``).
        tolerance: how far from 1 a length may be and the rotation be kept as it is.

    Returns:
        ``q`` itself when every row is unit within ``tolerance``, else a normalised copy (noted in ``repairs``).
    """
    squared = np.einsum("ij,ij->i", q, q)
    if len(q) == 0 or (squared.min() >= (1 - tolerance) ** 2 and squared.max() <= (1 + tolerance) ** 2):
        return q  # NaN fails both comparisons
    largest = np.abs(q).max(axis=1)
    unusable = ~(largest > 0) | ~np.isfinite(largest)  # NaN and infinity too
    scaled = q / np.where(unusable, 1.0, largest)[:, None]  # squares of 1e300 would overflow
    length = largest * np.sqrt(np.einsum("ij,ij->i", scaled, scaled))
    if unusable.any():
        first, count = first_bad_row(unusable)
        more = f" ({count} rotations so)" if count > 1 else ""
        raise InputError(
            f"{row_label(first)}: rotation {q[first].tolist()} is zero or not finite, so it is no rotation{more}",
            str(path),
        )
    off = np.abs(length - 1.0) > tolerance
    if not off.any():
        return q
    first, count = first_bad_row(off)
    repairs.note(
        "rotations that were not unit quaternions normalised", f"{row_label(first)}, length {length[first]:.6g}", count
    )
    return scaled / (length / largest)[:, None]


def check_key_times(times: np.ndarray, what: str, path: Path) -> None:
    """Key times ``(T,)`` float64: at least one, finite, >= 0 and strictly increasing.

    Args:
        what: the sampler and its input accessor (``animation 0 'walk' sampler 2: input accessor 5``).
    """
    if len(times) == 0:
        raise InputError(f"{what} has no key times", str(path))
    steps = times[1:] - times[:-1]  # np.diff costs five times more on a short array
    if times[0] >= 0 and math.isfinite(times[-1]) and (len(steps) == 0 or steps.min() > 0):
        return  # a NaN or infinity inside makes a step NaN or negative
    require_finite(times, what, "key", path, limit=None)
    if times[0] < 0:
        raise InputError(f"{what}: key 0 is at {times[0]:g} s; key times must be >= 0", str(path))
    if not (steps > 0).all():
        first, count = first_bad_row(~(steps > 0))
        raise InputError(
            f"{what}: key {first + 1} ({times[first + 1]:g} s) is not after key {first} "
            f"({times[first]:g} s); key times must increase strictly ({count} such keys)",
            str(path),
        )


def check_inverse_binds(
    matrices: np.ndarray, where: str, joint_label: Callable[[int], str], path: Path, leave_to_rules: bool = False
) -> None:
    """Inverse bind matrices ``(J, 4, 4)`` float64 (row-major): finite, with an invertible 3x3 part.

    Args:
        where: the skin and its accessor, for the message.
        joint_label: ``joint j (node n 'name')`` for joint ``j``, for the message.
        leave_to_rules: only refuse a finite value beyond MAX_MAGNITUDE (DQ011 reports the others).
    """
    finite = np.isfinite(matrices).all(axis=(1, 2))
    if leave_to_rules:
        matrices = np.where(np.isfinite(matrices), matrices, 0.0)
    elif not finite.all():
        first, count = first_bad_row(~finite)
        raise InputError(
            f"{where}: the inverse bind matrix of {joint_label(first)} holds NaN or infinity "
            f"({_rows(count, 'joint')} so)",
            str(path),
        )
    huge = (np.abs(matrices) > MAX_MAGNITUDE).any(axis=(1, 2))
    if huge.any():
        first, count = first_bad_row(huge)
        raise InputError(
            f"{where}: the inverse bind matrix of {joint_label(first)} holds a value beyond the "
            f"{MAX_MAGNITUDE:g} dqtool computes with ({_rows(count, 'joint')} so)",
            str(path),
        )
    if leave_to_rules:
        return
    singular = singular_transforms(matrices)
    if singular.any():
        first, count = first_bad_row(singular)
        raise InputError(
            f"{where}: the inverse bind matrix of {joint_label(first)} is singular (zero or flat "
            f"scale), so it gives no bind pose ({_rows(count, 'joint')} so)",
            str(path),
        )


def check_weights(
    weights: np.ndarray, accessors: list[int], where: str, path: Path, leave_to_rules: bool = False
) -> None:
    """Skin weights ``(N, K)`` float32 of one primitive (its WEIGHTS_n sets side by side): finite, >= 0, and at
    least one above 0 on every vertex.

    Args:
        accessors: the WEIGHTS_n accessor indices, in order, four columns each.
        leave_to_rules: only refuse non-finite weights (DQ007 and DQ004 report the others).
    """
    bad = ~np.isfinite(weights) if leave_to_rules else ~np.isfinite(weights) | (weights < 0)
    if bad.any():
        first, count = first_bad_row(bad)
        column = int(np.argmax(bad[first]))
        raise InputError(
            f"{where}: WEIGHTS_{column // 4} accessor {accessors[column // 4]}: "
            f"{_rows(count, 'vertex')} have a negative or non-finite weight "
            f"(first: vertex {first}, {weights[first, column]:g})",
            str(path),
        )
    if leave_to_rules:
        return
    empty = ~(weights > 0).any(axis=1)
    if empty.any():
        first, count = first_bad_row(empty)
        names = ", ".join(f"WEIGHTS_{n} accessor {a}" for n, a in enumerate(accessors))
        raise InputError(
            f"{where}: {names}: {_rows(count, 'vertex')} have no weight above 0, so no joint moves "
            f"them (first: vertex {first})",
            str(path),
        )


def check_joint_range(joints: np.ndarray, joint_count: int, what: str, skin: str, path: Path) -> None:
    """JOINTS ``(N, 4)`` integers of a skinned primitive must index its skin's ``joint_count`` joints (every slot,
    a zero-weight one too: skinning looks each of them up).

    Args:
        what: the accessor, for the message (``mesh 0 primitive 0: JOINTS_0 accessor 3``).
        skin: the skin and the node that uses it (``skin 0 (node 2)``).
    """
    largest = int(joints.max(initial=0))
    if largest < joint_count:
        return
    first, count = first_bad_row(joints >= joint_count)
    raise InputError(
        f"{what} holds joint index {largest} but {skin} has {joint_count} joints "
        f"({_rows(count, 'vertex')} so, first: vertex {first})",
        str(path),
    )


class BatchedChecks:
    """The checks of many small arrays (a file's hundreds of samplers and skins) run together: one vectorised pass
    over all of them, and the per-array check above only when that pass finds something, to name it.

    Each ``add_*`` records an array and what its message would say; :meth:`run` checks everything, raising the
    first problem in the order added, and normalises non-unit rotations in place (the arrays given are views the
    reader keeps).
    """

    def __init__(self, repairs: Repairs, path: Path):
        self.repairs = repairs
        self.path = path
        self.times: list[tuple[np.ndarray, str]] = []
        self.finite: list[tuple[np.ndarray, str, str]] = []
        self.rotations: list[tuple[np.ndarray, Callable[[int], str], float]] = []
        self.binds: list[tuple[np.ndarray, str, Callable[[int], str]]] = []

    def add_key_times(self, times: np.ndarray, what: str) -> None:
        if len(times) == 0:
            raise InputError(f"{what} has no key times", str(self.path))
        self.times.append((times, what))

    def add_finite(self, values: np.ndarray, what: str, row_name: str) -> None:
        """``values`` must be finite and within MAX_MAGNITUDE (:func:`require_finite`)."""
        self.finite.append((values, what, row_name))

    def add_rotations(self, q: np.ndarray, row_label: Callable[[int], str], tolerance: float) -> None:
        """``q`` ``(R, 4)`` float64, a writable view: normalised in place when :meth:`run` finds it off unit."""
        self.rotations.append((q, row_label, tolerance))

    def add_inverse_binds(self, matrices: np.ndarray, where: str, joint_label: Callable[[int], str]) -> None:
        self.binds.append((matrices, where, joint_label))

    def run(self) -> None:
        if self.finite and not _within(np.concatenate([v.reshape(-1) for v, _, _ in self.finite]), MAX_MAGNITUDE):
            for values, what, row_name in self.finite:
                require_finite(values, what, row_name, self.path)
        if self.times and not _all_increasing([t for t, _ in self.times]):
            for times, what in self.times:
                check_key_times(times, what, self.path)
        if self.binds and not _all_invertible(np.concatenate([m for m, _, _ in self.binds])):
            for matrices, where, joint_label in self.binds:
                check_inverse_binds(matrices, where, joint_label, self.path)
        if self.rotations:
            squared = np.einsum("ij,ij->i", *[np.concatenate([q for q, _, _ in self.rotations])] * 2)
            tightest = min(tolerance for _, _, tolerance in self.rotations)
            if not (squared.min() >= (1 - tightest) ** 2 and squared.max() <= (1 + tightest) ** 2):
                for q, row_label, tolerance in self.rotations:
                    q[:] = unit_rotations(q, row_label, self.repairs, self.path, tolerance)


def _all_increasing(arrays: list[np.ndarray]) -> bool:
    """Every ``(T,)`` array finite, starting at 0 or later and strictly increasing."""
    times = np.concatenate(arrays)
    lengths = np.fromiter((len(a) for a in arrays), dtype=np.int64, count=len(arrays))
    starts = np.cumsum(lengths) - lengths
    steps = times[1:] - times[:-1]
    steps[starts[1:] - 1] = 1.0  # from one array's last key to the next one's first
    ends = starts + lengths - 1
    return bool(times[starts].min() >= 0 and np.isfinite(times[ends]).all() and (len(steps) == 0 or steps.min() > 0))


def _all_invertible(matrices: np.ndarray) -> bool:
    """Every ``(J, 4, 4)`` matrix finite and within MAX_MAGNITUDE, with a non-singular 3x3 part (as
    :func:`check_inverse_binds`)."""
    if not _within(matrices, MAX_MAGNITUDE):
        return False
    return not singular_transforms(matrices).any()
