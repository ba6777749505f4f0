"""The rule contract of ``dqtool validate`` and the context every rule's check receives (re-exported by
:mod:`dqtool.rig.rules`).

A :class:`Rule` has a stable ``code`` (``DQ001``...), a default :class:`Severity`, a one-line ``summary``, a ``fix``
hint naming the command that repairs it, and ``check(context)``: a function of a :class:`ValidationContext` that
yields :class:`Finding` objects.  A check may leave a finding's ``code``, ``severity`` and ``fix`` empty; the
validator fills them in from the rule.  Plugins register rules through the ``register_rules`` hook.

The context holds the asset and the options of the run (limb axis, order rule, tolerance) and computes, once,
what several rules need: rest-pose world transforms, each skin's joint parents, bind-pose joint transforms and the
limb geometry (which child each joint points at).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from typing import Any

import numpy as np

from ...animation import model_size
from ...errors import InputError, UsageError
from ...io.options import Problem
from ...mathx.matrices import singular_transforms
from ...model import AXES, Asset, Primitive, hierarchy_depth  # noqa: F401  (AXES: re-exported)
from ...skinning.limbs import DEFAULT_TOLERANCE_DEG, MIN_MEAN_LENGTH, Limbs, angle_degrees, parse_axis, skin_limbs  # noqa: F401

ORDERS = ("depth", "parents-first")


class Severity(StrEnum):
    """How bad a finding is: only ``error`` makes ``validate`` exit 1.  SARIF calls ``info`` ``note``."""

    ERROR = "error"
    WARNING = "warning"
    INFO = "info"


LOCATION_FIELDS = ("skin", "joint", "node", "name", "mesh", "primitive", "vertex", "animation", "channel", "time")


@dataclass(frozen=True)
class Finding:
    """One problem found by one rule.

    Attributes:
        message: one line naming the joint, vertex, accessor or channel concerned.
        code, severity, fix: filled from the rule when a check leaves them None.
        skin, joint: skin index and joint index within it (position in ``Skin.joints``).
        node: node index (the joint's node, or the node a channel targets).
        name: the joint's or node's name.
        mesh, primitive, vertex: where in the mesh data.
        animation, channel, time: where in the animations (time in seconds).
        data: the figures behind the verdict (angles, counts, shares), JSON-serialisable.
    """

    message: str
    code: str | None = None
    severity: Severity | None = None
    fix: str | None = None
    skin: int | None = None
    joint: int | None = None
    node: int | None = None
    name: str | None = None
    mesh: int | None = None
    primitive: int | None = None
    vertex: int | None = None
    animation: int | None = None
    channel: int | None = None
    time: float | None = None
    data: dict[str, Any] = field(default_factory=dict)

    def location(self) -> dict[str, Any]:
        """The location fields that are set, by name."""
        return {k: getattr(self, k) for k in LOCATION_FIELDS if getattr(self, k) is not None}

    def pointer(self) -> str:
        """A glTF-style JSON pointer to the most specific thing located (``/skins/0/joints/3``), or ``""``."""
        if self.animation is not None:
            tail = f"/channels/{self.channel}" if self.channel is not None else ""
            return f"/animations/{self.animation}{tail}"
        if self.mesh is not None:
            tail = f"/primitives/{self.primitive}" if self.primitive is not None else ""
            return f"/meshes/{self.mesh}{tail}"
        if self.skin is not None:
            tail = f"/joints/{self.joint}" if self.joint is not None else ""
            return f"/skins/{self.skin}{tail}"
        if self.node is not None:
            return f"/nodes/{self.node}"
        return ""


@dataclass(frozen=True)
class Rule:
    """A validation rule.

    Attributes:
        code: stable identifier, ``DQ001`` for built-ins; plugins should use their own prefix.
        name: short kebab-case name (``joint-depth-order``).
        severity: default severity of its findings.
        summary: one line: what the rule checks.
        fix: one line: what repairs it (the ``dqtool`` command where there is one).
        check: ``check(context) -> Iterable[Finding]``.
        help: the rationale: why the rule matters (docs, SARIF ``fullDescription``), optional.
        example: what a failing asset looks like, with the message it gets (docs), optional.
        details: markdown for the rule's docs section: how the check measures (thresholds, spaces), optional.
        autofix: what ``validate --fix`` does about the rule's findings; empty when it repairs nothing.
        needs_model: False for a rule that checks what the reader found (``context.problems``) rather than the
            model: it runs even when a file's problems leave no model to build (``context.asset`` is None).
    """

    code: str
    name: str
    severity: Severity
    summary: str
    fix: str
    check: Callable[[ValidationContext], Iterable[Finding]]
    help: str = ""
    example: str = ""
    details: str = ""
    autofix: str = ""
    needs_model: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "severity", Severity(self.severity))


@dataclass(frozen=True)
class SkinnedPrimitive:
    """A primitive deformed by a skin: ``asset.meshes[mesh].primitives[index]`` on instance node ``node``."""

    skin: int
    node: int
    mesh: int
    index: int
    primitive: Primitive

    def weights(self) -> tuple[np.ndarray, np.ndarray]:
        """``(joints (N, K) int64, weights (N, K) float64)`` of the primitive."""
        return np.asarray(self.primitive.joints, dtype=np.int64), np.asarray(self.primitive.weights, dtype=np.float64)

    def location(self) -> dict[str, int]:
        """The :class:`Finding` location fields of the primitive: ``skin``, ``mesh``, ``primitive``."""
        return {"skin": self.skin, "mesh": self.mesh, "primitive": self.index}


@dataclass
class ValidationContext:
    """What a rule's ``check`` receives: the asset, the run's options and derived data computed once.

    Attributes:
        asset: the asset under validation; None when the file's problems left no model to build (only the rules
            that do not need one run).
        axis: the signed limb axis in force (``"+y"``); with ``--axis auto`` the one detected.
        order: ``"depth"`` or ``"parents-first"``: the joint-order rule in force.
        tolerance_deg: how far (degrees) a limb axis may be off its limb.
        problems: what the lenient read recorded of the file (:class:`dqtool.io.options.Problem`): what the
            input gate would have refused.
        cache: derived data rules share, keyed by tuples that start with the computing function's name (a
            plugin's rule may memoise here too).
        target: the runtime the asset is for (``three``, ``babylon``, ``unity``, ``unreal``, ``godot``), or None.
        method: the skinning method the asset is baked for (``lbs``, ``dqs``, ``dqs-bc``).
        max_findings_per_rule: how many findings of one rule the report keeps (None: all); see :meth:`first`.
        omitted: per ``(code, severity)`` how many findings :meth:`first` left ungenerated (severity None: the
            rule's own), for the validator to count.
    """

    asset: Asset | None
    axis: str = "+y"
    order: str = "depth"
    tolerance_deg: float = DEFAULT_TOLERANCE_DEG
    problems: tuple[Problem, ...] = ()
    cache: dict[tuple, Any] = field(default_factory=dict, repr=False)
    target: str | None = None
    method: str = "dqs-bc"
    max_findings_per_rule: int | None = None
    omitted: dict[tuple[str, Severity | None], int] = field(default_factory=dict, repr=False)
    rule_code: str | None = field(default=None, repr=False)
    rule_kept: int = field(default=0, repr=False)
    _limbs: dict[int, Limbs] = field(default_factory=dict, repr=False)
    _parents: dict[int, np.ndarray] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.order not in ORDERS:
            raise UsageError(f"unknown order {self.order!r} (use one of {', '.join(ORDERS)})")
        if not np.isfinite(self.tolerance_deg) or not 0 <= self.tolerance_deg <= 180:
            raise UsageError(f"the tolerance must be an angle from 0 to 180 degrees, got {self.tolerance_deg!r}")

    def first(self, indices: np.ndarray, severity: Severity | None = None) -> np.ndarray:
        """The leading ``indices`` (``(M,)`` int64) the running rule still has room for, each to yield one finding.

        A check that yields one finding per joint (or node) loops over ``context.first(flagged)`` instead of
        ``flagged``: the findings past the rule's ``max_findings_per_rule`` are then counted (as ``severity``, None
        for the rule's own) instead of built, which keeps a 50,000-joint skin with a finding per joint cheap.
        """
        indices = np.asarray(indices)
        if self.max_findings_per_rule is None or self.rule_code is None:
            return indices
        room = max(self.max_findings_per_rule - self.rule_kept, 0)
        if len(indices) > room:
            key = (self.rule_code, severity)
            self.omitted[key] = self.omitted.get(key, 0) + len(indices) - room
        return indices[:room]

    @property
    def axis_vector(self) -> np.ndarray:
        """``(3,)`` float64 unit vector of ``axis``."""
        return parse_axis(self.axis)

    @cached_property
    def node_depth(self) -> np.ndarray:
        """``(Nn,)`` int64 depth of every node.

        Raises:
            InputError: the node hierarchy has a cycle.
        """
        try:
            return hierarchy_depth(self.asset.nodes.parents)
        except ValueError:
            raise InputError("the node hierarchy has a cycle", self.asset.source_path) from None

    @cached_property
    def rest_globals(self) -> np.ndarray:
        """``(Nn, 4, 4)`` float64 world transforms of every node in the rest pose (node TRS or matrix)."""
        from ...animation import rest_global_matrices

        _ = self.node_depth  # raises InputError on a cycle before composing
        return rest_global_matrices(self.asset)

    def joint_parents(self, skin: int) -> np.ndarray:
        """``(J,)`` int64 parent joint index (within the skin) of each joint of skin ``skin``, -1 for its roots."""
        if skin not in self._parents:
            _ = self.node_depth  # raises InputError on a cycle (joint_parents would loop)
            self._parents[skin] = self.asset.skins[skin].joint_parents(self.asset.nodes)
        return self._parents[skin]

    def skin_depth(self, skin: int) -> np.ndarray:
        """``(J,)`` int64 depth of each joint in the skin's own joint hierarchy (0 at its roots)."""
        return hierarchy_depth(self.joint_parents(skin))

    def joint_rest_globals(self, skin: int) -> np.ndarray:
        """``(J, 4, 4)`` float64 rest world transforms of the skin's joints."""
        return self.rest_globals[np.asarray(self.asset.skins[skin].joints, dtype=np.int64)]

    def bind_globals(self, skin: int) -> np.ndarray:
        """``(J, 4, 4)`` float64 world transforms at bind time (inverses of the inverse bind matrices).

        A singular inverse bind matrix gets its pseudo-inverse, one holding NaN or infinity (let into the model by
        validate's lenient read) the identity (DQ011 reports both).
        """
        key = ("bind_globals", skin)
        if key not in self.cache:
            inverse_bind = np.asarray(self.asset.skins[skin].inverse_bind, dtype=np.float64)
            finite = np.isfinite(inverse_bind).all(axis=(1, 2))
            singular = singular_transforms(inverse_bind) & finite
            regular = ~singular & finite
            out = np.tile(np.eye(4), (len(inverse_bind), 1, 1))
            try:
                out[regular] = np.linalg.inv(inverse_bind[regular])
            except np.linalg.LinAlgError:  # a last row other than 0 0 0 1 can make it singular all the same
                out[regular] = np.linalg.pinv(inverse_bind[regular])
            out[singular] = np.linalg.pinv(inverse_bind[singular])
            self.cache[key] = out
        return self.cache[key]

    def limbs(self, skin: int) -> Limbs:
        """Rest-pose :class:`Limbs` of skin ``skin``."""
        if skin not in self._limbs:
            self._limbs[skin] = skin_limbs(self.joint_parents(skin), self.joint_rest_globals(skin), self.model_size)
        return self._limbs[skin]

    @cached_property
    def skinned_primitives(self) -> list[SkinnedPrimitive]:
        """Each (skin, mesh, primitive) deformed by a skin and carrying joints and weights, once."""
        seen, out = set(), []
        for instance in self.asset.skinned_instances():
            if not 0 <= instance.skin < len(self.asset.skins) or not 0 <= instance.mesh < len(self.asset.meshes):
                continue
            for index, primitive in enumerate(self.asset.meshes[instance.mesh].primitives):
                key = (instance.skin, instance.mesh, index)
                if primitive.joints is None or primitive.weights is None or key in seen:
                    continue
                seen.add(key)
                out.append(SkinnedPrimitive(instance.skin, instance.node, instance.mesh, index, primitive))
        return out

    @cached_property
    def weighted_primitives(self) -> list[SkinnedPrimitive]:
        """Each skinned (mesh, primitive) once (the first skin using it), for rules about the weights alone."""
        seen, out = set(), []
        for item in self.skinned_primitives:
            if (item.mesh, item.index) not in seen:
                seen.add((item.mesh, item.index))
                out.append(item)
        return out

    @cached_property
    def model_size(self) -> float:
        """:func:`dqtool.animation.model_size` of the asset, computed once."""
        return model_size(self.asset)

    @cached_property
    def world_model_size(self) -> float:
        """The diagonal of the bounding box of every skinned vertex posed at rest, in world space (model units):
        what the skins put where at rest, whatever scale a root or the mesh's own units carry.  Without skinned
        vertices the rest joints' box; 1.0 when there is nothing."""
        points = [self._rest_world_points(item) for item in self.skinned_primitives]
        if not points and self.asset.skins:
            points = [self.joint_rest_globals(s)[:, :3, 3] for s in range(len(self.asset.skins))]
        stacked = np.concatenate(points) if points else np.zeros((0, 3))
        stacked = stacked[np.all(np.isfinite(stacked), axis=1)]
        size = float(np.linalg.norm(stacked.max(axis=0) - stacked.min(axis=0))) if len(stacked) else 0.0
        return size if size > 0 else 1.0

    def _rest_world_points(self, item: SkinnedPrimitive) -> np.ndarray:
        """``(N, 3)`` float64 the primitive's vertices skinned (linearly) with the rest pose: world space."""
        rest = self.joint_rest_globals(item.skin) @ np.asarray(self.asset.skins[item.skin].inverse_bind, np.float64)
        positions = np.asarray(item.primitive.positions, dtype=np.float64)
        joints = np.asarray(item.primitive.joints, dtype=np.int64)
        weights = np.asarray(item.primitive.weights, dtype=np.float64)
        usable = (joints >= 0) & (joints < len(rest))
        weights = np.where(usable, weights, 0.0)
        total = weights.sum(axis=1, keepdims=True)
        weights = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
        out = np.zeros_like(positions)
        for k in range(joints.shape[1]):
            rows = rest[np.where(usable[:, k], joints[:, k], 0), :3]
            out += weights[:, k, None] * (np.einsum("nab,nb->na", rows[:, :, :3], positions) + rows[:, :, 3])
        return out[total[:, 0] > 0]

    @property
    def metres_per_unit(self) -> float:
        """Metres per model unit: 1 for glTF, the stage's ``metersPerUnit`` for USD."""
        return float(self.asset.passthrough.get("usd", {}).get("metersPerUnit", 1.0) or 1.0)

    def joint_label(self, skin: int, joint: int) -> str:
        """``joint 3 'LeftArm'`` (``of skin 1`` added when the asset has several skins)."""
        node = int(self.asset.skins[skin].joints[joint])
        of_skin = f" of skin {skin}" if len(self.asset.skins) > 1 else ""
        return f"joint {joint} {self.node_name(node)!r}{of_skin}"

    def node_name(self, node: int) -> str:
        """The node's name, or ``node N`` when it has none."""
        names = self.asset.nodes.names
        return names[node] if 0 <= node < len(names) and names[node] else f"node {node}"

    def primitive_label(self, item: SkinnedPrimitive) -> str:
        """``mesh 0 'Body' primitive 1``."""
        mesh = self.asset.meshes[item.mesh]
        named = f" {mesh.name!r}" if mesh.name else ""
        return f"mesh {item.mesh}{named} primitive {item.index}"
