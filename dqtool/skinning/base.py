"""The contract between the skinning pipeline and a skinning method (built-in or a plugin's), and the helpers every
method shares.

A method receives a :class:`SkinningJob` for one primitive and a batch of F frames and returns :class:`Deformed`.
The helpers check a job (:func:`check_job`, :func:`job_influences`) and a method's options (:func:`check_options`
for a method, :func:`parse_options` for the host's text), pick each vertex's top joint (:func:`top_joint`), and
lend large output arrays that the holder of a result gives back for the next frame batch (:class:`OutputPool`).
Plugins reach all of this through :mod:`dqtool.extension`.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from ..errors import InputError, UsageError


@dataclass(frozen=True)
class Param:
    """One option of a skinning method, as ``dqtool methods`` lists it and ``pose``/``bake`` pass it.

    Attributes:
        name: keyword name passed to ``deform`` (``strength``).
        default: the default value.
        help: one line.
        parse: turns the command-line string into the value (default: ``float``).
    """

    name: str
    default: Any
    help: str
    parse: Callable[[str], Any] = float


@dataclass
class SkinningJob:
    """Everything a method may need to deform one primitive over F frames.

    Attributes:
        positions: ``(N, 3)`` or ``(F, N, 3)`` float64 bind-space positions (morph targets already applied; a
            leading frame axis when morph weights are animated).
        normals: same shape as positions, or None.
        tangents: same shape as positions (xyz only), or None.
        joints: ``(N, K)`` int64 joint indices into the skin.
        weights: ``(N, K)`` float64 weights (as stored; methods do not renormalise).
        skin_matrices: ``(F, J, 4, 4)`` float64 ``global · inverseBind`` per joint.
        joint_globals: ``(F, J, 4, 4)`` float64 world transforms of the joints.
        joint_parents: ``(J,)`` int64 parent joint index within the skin, or -1.
        rest_globals: ``(J, 4, 4)`` float64 world transforms of the joints in the rest pose.
        rest_positions: ``(N, 3)`` float64 world positions of the vertices in the rest pose (the unmorphed mesh
            skinned with the rest-pose matrices), or None: then the (first frame's) ``positions`` stand in.
        radii: ``(N,)`` float64 stored joint radii (``_DQ_RADIUS``) or None to compute on demand.
        triangles: ``(T, 3)`` int64 triangles (for methods that recompute normals), possibly empty.
        cache: scratch space for what a method derives from the rest mesh alone (joint radii, say).  The pipeline
            hands the same dict to every frame batch of one primitive, so such data is computed once per bake
            (the pipeline keeps its own per-primitive data there too, under keys starting with ``"pipeline"``).
    """

    positions: np.ndarray
    normals: np.ndarray | None
    tangents: np.ndarray | None
    joints: np.ndarray
    weights: np.ndarray
    skin_matrices: np.ndarray
    joint_globals: np.ndarray
    joint_parents: np.ndarray
    rest_globals: np.ndarray
    rest_positions: np.ndarray | None = None
    radii: np.ndarray | None = None
    triangles: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))
    cache: dict[Any, Any] = field(default_factory=dict)

    @property
    def frame_count(self) -> int:
        return int(self.skin_matrices.shape[0])


@dataclass
class Deformed:
    """A method's result for one primitive.

    Attributes:
        positions: ``(F, N, 3)`` float64 world-space positions.
        normals: ``(F, N, 3)`` float64 unit normals, or None when the job had none.
        tangents: ``(F, N, 3)`` float64 unit tangents (xyz), or None.
        stats: optional figures the method reports (e.g. how many vertices it compensated).
    """

    positions: np.ndarray
    normals: np.ndarray | None = None
    tangents: np.ndarray | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    def __enter__(self) -> Deformed:
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Leaving ``with method.deform(job) as result:`` gives the result's arrays back (:func:`give_back`)."""
        give_back(self)


class SkinningMethod(Protocol):
    """What a skinning method looks like to the host."""

    name: str
    description: str
    params: tuple[Param, ...]

    def deform(self, job: SkinningJob, **options: Any) -> Deformed: ...


# ----------------------------------------------------------------------------------------------- the job
def check_job(job: SkinningJob) -> None:
    """Raise InputError unless the job's arrays have consistent shapes and valid joint indices."""
    joints, weights = np.asarray(job.joints), np.asarray(job.weights)
    if joints.ndim != 2 or joints.shape != weights.shape:
        raise InputError(f"joints {joints.shape} and weights {weights.shape} must both be (N, K)")
    n, _ = joints.shape
    mats = np.asarray(job.skin_matrices)
    if mats.ndim != 4 or mats.shape[-2:] != (4, 4):
        raise InputError(f"skin matrices must be (F, J, 4, 4), got {mats.shape}")
    frames, joint_count = mats.shape[:2]
    for name in ("positions", "normals", "tangents"):
        array = getattr(job, name)
        if array is None:
            if name == "positions":
                raise InputError("the job has no positions")
            continue
        shape = np.shape(array)
        if shape not in ((n, 3), (frames, n, 3)):
            raise InputError(f"{name} must be ({n}, 3) or ({frames}, {n}, 3) to match the weights, got {shape}")
    bad = (weights != 0) & ((joints < 0) | (joints >= joint_count))
    if bad.any():
        vertex, influence = (int(i) for i in np.argwhere(bad)[0])
        raise InputError(
            f"vertex {vertex} influence {influence}: joint index {int(joints[vertex, influence])} is out of range "
            f"(the skin has {joint_count} joints)"
        )


def job_influences(job: SkinningJob) -> tuple[np.ndarray, np.ndarray]:
    """Check the job, then its ``(N, K)`` int64 joints (zero-weight slots with a bad index set to 0) and weights."""
    check_job(job)
    joints = np.asarray(job.joints, dtype=np.int64)
    weights = np.asarray(job.weights, dtype=np.float64)
    joint_count = np.shape(job.skin_matrices)[1]
    return np.where((joints >= 0) & (joints < joint_count), joints, 0), weights


# ----------------------------------------------------------------------------------------------- options
def check_option_names(method: Any, names: Iterable[str]) -> None:
    """Raise UsageError naming every one of ``names`` that is not one of the method's params."""
    params = [p.name for p in method.params]
    unknown = sorted(set(names) - set(params))
    if unknown:
        takes = ", ".join(params) or "no options"
        raise UsageError(f"method {method.name!r} does not take {', '.join(unknown)} (it takes: {takes})")


def check_options(method: Any, options: dict[str, Any]) -> dict[str, Any]:
    """What a method's ``deform`` does first: its options with defaults filled in.

    Raises:
        UsageError: a name the method does not take.
    """
    check_option_names(method, options)
    return {p.name: options.get(p.name, p.default) for p in method.params}


def parse_options(method: Any, raw: dict[str, Any]) -> dict[str, Any]:
    """What the host does with the options a user gave: strings parsed by each Param, None left out (the default).

    Raises:
        UsageError: an option the method does not take, or a value its parser rejects.
    """
    given = {key: value for key, value in raw.items() if value is not None}
    check_option_names(method, given)
    params = {p.name: p for p in method.params}
    options = {}
    for key, value in given.items():
        try:
            options[key] = params[key].parse(value) if isinstance(value, str) else value
        except (ValueError, TypeError) as error:
            raise UsageError(f"bad value {value!r} for {key}: {error}") from None
    return options


def top_joint(joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``(N, K)`` int64, ``(N, K)`` float64 -> ``(N,)`` int64 joint of the largest weight (ties: lowest joint).

    The tie rule makes the choice independent of influence order.
    """
    largest = weights.max(axis=1, keepdims=True)
    candidates = np.where(weights == largest, joints, np.iinfo(np.int64).max)
    return candidates.min(axis=1)


# ----------------------------------------------------------------------------------------------- outputs
REUSE_BYTES = 1 << 23
"""Outputs from this size on come from the pool, which can hand out memory given back by an earlier result."""

POOL_BUFFERS = 6
"""Given-back buffers the pool keeps at most (beyond, the oldest is let go)."""


class OutputPool:
    """Large output arrays lent to a method and given back by whoever holds the result.

    A fresh 100 MB array costs tens of milliseconds of page faults before the first value is written, more than
    skinning a few frames; a bake skins its frames in batches of one size, so a batch can write into the memory of
    the previous batch's outputs.  Which memory is free is said explicitly, never guessed: the holder of a
    :class:`Deformed` gives it back (:meth:`give_back`, or leaves a ``with`` block over the result) once no array
    of its own refers to it any more.  Memory that is not given back is never handed out again; it goes away
    with its last array, as any numpy array's does.
    """

    def __init__(self, keep: int = POOL_BUFFERS):
        self.keep = keep
        self._free: list[np.ndarray] = []
        # buffers this pool made, by id, for as long as something holds them (the lent ones are not held here)
        self._made: weakref.WeakValueDictionary[int, np.ndarray] = weakref.WeakValueDictionary()
        self._lock = threading.Lock()

    def array(self, shape: tuple[int, ...]) -> np.ndarray:
        """Uninitialised float64 array of ``shape``: below REUSE_BYTES plain ``np.empty``, else lent from the pool
        (a given-back buffer of the same size, or a new one)."""
        nbytes = int(np.prod(shape)) * 8
        if nbytes < REUSE_BYTES:
            return np.empty(shape)
        with self._lock:
            for index, buffer in enumerate(self._free):
                if buffer.nbytes == nbytes:
                    del self._free[index]
                    return buffer.view(np.float64).reshape(shape)
            buffer = np.empty(nbytes, np.uint8)
            self._made[id(buffer)] = buffer
            return buffer.view(np.float64).reshape(shape)

    def give_back(self, *results: Deformed | np.ndarray | None) -> None:
        """Return the memory of results (or arrays) the caller is done with: the promise is that no array the
        caller keeps refers to it.  Arrays the pool did not lend, None, and memory already given back are
        ignored."""
        with self._lock:
            for array in _arrays(results):
                buffer = _memory_owner(array)
                if self._made.get(id(buffer)) is not buffer or any(buffer is free for free in self._free):
                    continue
                self._free.append(buffer)
                if len(self._free) > self.keep:
                    self._free.pop(0)

    def clear(self) -> None:
        """Let go of every given-back buffer (its memory goes back to the system)."""
        with self._lock:
            self._free.clear()


def _arrays(results: Iterable[Deformed | np.ndarray | None]) -> list[np.ndarray]:
    out = []
    for item in results:
        if isinstance(item, Deformed):
            out.extend(a for a in (item.positions, item.normals, item.tangents) if isinstance(a, np.ndarray))
        elif isinstance(item, np.ndarray):
            out.append(item)
    return out


def _memory_owner(array: np.ndarray) -> np.ndarray:
    """The array at the end of ``array``'s chain of views (the one holding the memory)."""
    while isinstance(array.base, np.ndarray):
        array = array.base
    return array


OUTPUTS = OutputPool()
"""The pool the built-in methods and :func:`output_array` use."""


def output_array(shape: tuple[int, ...]) -> np.ndarray:
    """``np.empty(shape)`` float64, lent by :data:`OUTPUTS` when large (see :class:`OutputPool`)."""
    return OUTPUTS.array(shape)


def empty_outputs(job: SkinningJob) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Uninitialised ``(F, N, 3)`` float64 positions and, where the job has them, normals and tangents (from
    :data:`OUTPUTS`)."""
    shape = (job.frame_count, len(job.joints), 3)
    return (
        output_array(shape),
        None if job.normals is None else output_array(shape),
        None if job.tangents is None else output_array(shape),
    )


def give_back(*results: Deformed | np.ndarray | None) -> None:
    """Give results (or arrays) back to :data:`OUTPUTS` once nothing refers to them (:meth:`OutputPool.give_back`)."""
    OUTPUTS.give_back(*results)


def release_buffers() -> None:
    """Let go of the given-back output buffers of :data:`OUTPUTS`."""
    OUTPUTS.clear()
