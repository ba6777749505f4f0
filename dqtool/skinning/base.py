"""The contract between the skinning pipeline and a skinning method (built-in or a plugin's).

A method receives a :class:`SkinningJob` for one primitive and a batch of F frames and returns :class:`Deformed`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np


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


class SkinningMethod(Protocol):
    """What a skinning method looks like to the host."""

    name: str
    description: str
    params: tuple[Param, ...]

    def deform(self, job: SkinningJob, **options: Any) -> Deformed: ...
