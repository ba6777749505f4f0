"""Fit a template rig to one patient's measurements (``dqtool individualize``).

The rules (docs/individualize.md):

- each measured length scales the segments between its two joints along their bones (bone directions never
  change, joints stay connected, so the re-measured length equals the target);
- each extent (a foot's heel-to-toe length) scales its chain like a length, by the factor that makes the
  re-measured extent come out right;
- each girth sets the radial factor round its bone at ``at``, blended over the surface by the skin weights
  (:mod:`dqtool.individualize.deform`); girths are met by a few rounds of re-measuring and correcting, because a
  vertex near a joint also follows the neighbouring bone (extents and stature are solved in the same rounds);
- every other segment of the skeleton, and the radial size of bones with no girth, takes one global factor ``k``:
  the factor that makes the stature (a ``height`` measurement) come out right when it is given; otherwise the
  geometric mean of the measured length ratios (1 when no length is given), and the stature follows;
- rest transforms (node translations) and inverse bind matrices are rebuilt, joint radii recomputed when the asset
  stores them, morph targets scaled with their region;
- animations: a translation key of a joint scales with its parent's bone; the skeleton root's motion scales with
  its height above the floor (leg length), so a walk does not slide; with a height measurement the soles stay on
  the floor they stood on.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .. import animation as anim
from ..errors import InputErrors
from ..model import Asset
from ..skinning.limbs import detect_asset_axis
from ..skinning.pipeline import RADIUS_ATTRIBUTE, attach_radii
from .coupling import COUPLED, limiting_geometry, radial_shares
from .deform import SkinModel, fit_primitive, joint_factors, new_bind_positions, skin_model
from .kinds import kind_of
from .measure import RestGeometry, check_joints, measure_site, rest_geometry
from .profiles import Profile, Site
from .segments import Goal, SegmentPlan, plan_segments
from .solve import CoupledSecant, coupled_start

CONVERGED = 2e-4
"""Relative residual under which a girth or the stature counts as met (a tenth of the tightest tolerance)."""
MAX_ROUNDS = 25


@dataclass(frozen=True)
class Request:
    """One requested value: a measurement name, a side (``left``, ``right``, or ``both`` for every side the
    profile defines) and the value in millimetres."""

    name: str
    side: str
    value_mm: float


@dataclass
class FitResult:
    """What a fit did.

    Attributes:
        goals: every target, with the template's value.
        achieved_mm: per goal, the fitted rig's re-measured value.
        k: the global factor.
        rounds: re-measuring rounds used.
        warnings: one line each.
    """

    goals: list[Goal]
    achieved_mm: list[float]
    k: float
    rounds: int
    warnings: list[str] = field(default_factory=list)


@dataclass
class _Parameters:
    """What the re-measuring rounds solve for: the global factor, a radial factor per girth, a segment factor per
    extent."""

    k: float
    radial: np.ndarray
    extent: np.ndarray


def resolve_goals(asset: Asset, profile: Profile, requests: list[Request], geometry: RestGeometry) -> list[Goal]:
    """One goal per requested side, with the template's value measured on ``geometry``.

    Raises:
        InputErrors: a name the profile lacks, a side it does not define, joints the rig lacks (all at once).
    """
    problems = check_joints(profile, asset, sorted({r.name for r in requests if r.name in profile.definitions}))
    goals = []
    for request in requests:
        definition = profile.definitions.get(request.name)
        if definition is None:
            problems.append(f"profile {profile.name!r} defines no measurement {request.name!r}")
            continue
        sites = definition.sites if request.side == "both" else [s for s in definition.sites if s.side == request.side]
        if not sites:
            problems.append(f"{request.name}: profile {profile.name!r} defines no {request.side} side")
        if problems:
            continue
        for site in sites:
            template, _ = measure_site(geometry, definition.kind, site)
            if template <= 0:
                problems.append(f"{request.name}: the template measures 0 there ({', '.join(site.joints)})")
                continue
            nodes = tuple(geometry.lookup[j] for j in site.joints)
            goals.append(
                Goal(
                    request.name,
                    site.side,
                    definition.kind,
                    nodes,
                    site.at,
                    request.value_mm,
                    template,
                    site.joints,
                    site.horizontal,
                )
            )
    if problems:
        raise InputErrors([f"{asset.source_path or 'template'}: {p}" for p in problems])
    return goals


def individualize(asset: Asset, profile: Profile, requests: list[Request]) -> tuple[Asset, FitResult]:
    """A fitted copy of ``asset`` and what the fit achieved (the input is not changed)."""
    template = rest_geometry(asset, profile)
    goals = resolve_goals(asset, profile, requests, template)
    lengths, girths, extents, heights = (
        [g for g in goals if kind_of(g.kind).solve == solve]
        for solve in ("segment", "radial", "segment-solved", "global")
    )
    height = heights[0] if heights else None
    profile_nodes = {template.lookup[j] for j in profile.all_joints() if j in template.lookup}
    plan = plan_segments(asset, lengths + extents, profile_nodes)
    models = {s: skin_model(asset, s, plan, girths) for s in range(len(asset.skins))}
    keep_floor = any(kind_of(d.kind).solve == "global" for d in profile.definitions.values())
    parameters = _Parameters(
        _initial_k(lengths, height), np.array([g.ratio for g in girths]), np.array([g.ratio for g in extents])
    )
    shares = radial_shares(asset, template, models, girths)
    steered = girths + extents + ([height] if height is not None else [])
    solver = CoupledSecant(*coupled_start(shares, len(steered), COUPLED))

    def evaluate(values: _Parameters) -> list[float]:
        for goal, factor in zip(extents, values.extent):
            plan.set_factor(goal, factor)
        fitted = apply_fit(asset, plan, models, values, template, keep_floor, positions_only=True)
        geometry = rest_geometry(fitted, profile, same_topology=template)
        return [_measure_goal(geometry, g) for g in goals]

    for rounds in range(1, MAX_ROUNDS + 1):
        achieved = evaluate(parameters)
        if _converged(goals, achieved) or rounds == MAX_ROUNDS:
            break
        columns = _measured_columns(parameters, solver.coupled, steered, goals, achieved, evaluate)
        _update(parameters, steered, len(girths), len(extents), goals, achieved, solver, columns)
    for goal, factor in zip(extents, parameters.extent):
        plan.set_factor(goal, factor)
    fitted = apply_fit(asset, plan, models, parameters, template, keep_floor)
    warnings = _warnings(goals, achieved, height) + _limits(girths, goals, achieved, shares)
    if RADIUS_ATTRIBUTE in _attribute_names(fitted):
        attach_radii(fitted, axis=_stored_axis(asset))
    return fitted, FitResult(goals, achieved, parameters.k, rounds, warnings)


def _initial_k(lengths: list[Goal], height: Goal | None) -> float:
    if height is not None:
        return height.ratio
    if lengths:
        return float(np.exp(np.mean([np.log(g.ratio) for g in lengths])))
    return 1.0


def _measure_goal(geometry: RestGeometry, goal: Goal) -> float:
    site = Site(goal.side, *(goal.joints or (None, None)), at=goal.at, horizontal=goal.horizontal)
    return measure_site(geometry, goal.kind, site)[0]


def _converged(goals: list[Goal], achieved: list[float]) -> bool:
    return all(
        abs(a / g.target_mm - 1.0) < CONVERGED for g, a in zip(goals, achieved) if kind_of(g.kind).solve != "segment"
    )


def _update(
    parameters: _Parameters,
    steered: list[Goal],
    girths: int,
    extents: int,
    goals: list[Goal],
    achieved: list[float],
    solver: CoupledSecant,
    columns: dict[int, np.ndarray] | None = None,
) -> None:
    """One correcting round on every solved factor at once (:mod:`.solve`): radial factors by their girths'
    misses, extent factors by their extents', ``k`` by the stature's, coupled girths together."""
    x = _unknowns(parameters, len(steered))
    x = np.exp(solver.step(x, _misses(steered, goals, achieved), columns))
    parameters.radial = x[:girths]
    parameters.extent = x[girths : girths + extents]
    if len(steered) > girths + extents:
        parameters.k = float(x[-1])


def _unknowns(parameters: _Parameters, count: int) -> np.ndarray:
    """``(count,)`` float64: the logs of the solved factors (radial, extent, then ``k``)."""
    return np.log(np.concatenate([parameters.radial, parameters.extent, [parameters.k]])[:count])


def _misses(steered: list[Goal], goals: list[Goal], achieved: list[float]) -> np.ndarray:
    achieved_of = {id(g): a for g, a in zip(goals, achieved)}
    return np.log(np.array([max(achieved_of[id(g)], 1e-12) / g.target_mm for g in steered]))


def _measured_columns(parameters, coupled, steered, goals, achieved, evaluate, step: float = 0.01):
    """Unknown -> ``(n,)`` float64 ``dm/dx_j`` by a forward difference in log space, for each coupled unknown."""
    if not len(coupled):
        return {}
    x = _unknowns(parameters, len(steered))
    base = _misses(steered, goals, achieved)
    girths, extents = len(parameters.radial), len(parameters.extent)
    columns = {}
    for j in coupled:
        probe = x.copy()
        probe[j] += step
        factors = np.exp(probe)
        values = _Parameters(
            float(factors[-1]) if len(steered) > girths + extents else parameters.k,
            factors[:girths],
            factors[girths : girths + extents],
        )
        columns[int(j)] = (_misses(steered, goals, evaluate(values)) - base) / step
    return columns


def _limits(girths: list[Goal], goals: list[Goal], achieved: list[float], shares: np.ndarray) -> list[str]:
    """For each girth the rounds left outside its tolerance, the geometry that limits it (when one does)."""
    achieved_of = {id(g): a for g, a in zip(goals, achieved)}
    out = []
    for i, goal in enumerate(girths):
        reached = achieved_of[id(goal)]
        if abs(reached - goal.target_mm) <= kind_of(goal.kind).tolerance_mm(goal.target_mm):
            continue
        why = limiting_geometry(i, girths, shares)
        if why:
            out.append(f"{goal.label}: {reached:.1f} mm of {goal.target_mm:.1f} mm; {why}")
    return out


def _warnings(goals: list[Goal], achieved: list[float], height: Goal | None) -> list[str]:
    """A stature the rounds could not reach: the measured segments fix (nearly) all of the height."""
    if height is None:
        return []
    reached = achieved[next(i for i, g in enumerate(goals) if g is height)]
    if abs(reached / height.target_mm - 1.0) <= CONVERGED:
        return []
    return [
        f"stature: {reached:.1f} mm of {height.target_mm:.1f} mm; the unmeasured segments cannot make up the "
        "difference (the measured lengths fix most of the height)"
    ]


def _attribute_names(asset: Asset) -> set[str]:
    return {name for mesh in asset.meshes for p in mesh.primitives for name in p.attributes}


def _stored_axis(asset: Asset) -> str:
    return detect_asset_axis(asset)[0]


# --- applying one set of parameters ---------------------------------------------------------------------------------


def apply_fit(
    asset: Asset,
    plan: SegmentPlan,
    models: dict[int, SkinModel],
    parameters: _Parameters,
    template: RestGeometry,
    keep_floor: bool,
    positions_only: bool = False,
) -> Asset:
    """A copy of ``asset`` with the joints moved, the meshes fitted, the inverse binds and animations rebuilt
    (with ``positions_only``, the meshes' normals, tangents and morph targets left as they were)."""
    fitted = copy.copy(asset)
    fitted.nodes = copy.deepcopy(asset.nodes)
    factors = plan.factors(parameters.k)
    _scale_translations(fitted, factors)
    fitted.skins = [copy.copy(skin) for skin in asset.skins]
    fitted.meshes = [copy.copy(mesh) for mesh in asset.meshes]
    for mesh in fitted.meshes:
        mesh.primitives = list(mesh.primitives)
    fitted_primitives: set[tuple[int, int]] = set()
    for skin_index, model in models.items():
        moved = new_bind_positions(model, factors)
        fitted.skins[skin_index].inverse_bind = _inverse_binds(model.bind, moved)
        along, isotropic = joint_factors(model, asset, factors, parameters.k, plan.top_joints)
        for instance in asset.instances:
            if instance.skin != skin_index:
                continue
            for p, primitive in enumerate(asset.meshes[instance.mesh].primitives):
                if primitive.joints is None or primitive.weights is None or (instance.mesh, p) in fitted_primitives:
                    continue
                fitted_primitives.add((instance.mesh, p))
                fitted.meshes[instance.mesh].primitives[p] = fit_primitive(
                    primitive, model, moved, along, isotropic, parameters.radial, parameters.k, positions_only
                )
    fitted.animations = _scaled_animations(asset, factors)
    _move_roots(fitted, asset, plan, template, keep_floor)
    return fitted


def _scale_translations(asset: Asset, factors: np.ndarray) -> None:
    nodes = asset.nodes
    nodes.translation = nodes.translation * factors[:, None]
    if nodes.matrix is not None and nodes.has_matrix is not None:
        nodes.matrix = nodes.matrix.copy()
        nodes.matrix[:, :3, 3] *= factors[:, None]


def _inverse_binds(bind: np.ndarray, moved: np.ndarray) -> np.ndarray:
    new_bind = bind.copy()
    new_bind[:, :3, 3] = moved
    return np.linalg.inv(new_bind)


def _scaled_animations(asset: Asset, factors: np.ndarray) -> list:
    animations = []
    for animation in asset.animations:
        copied = copy.copy(animation)
        copied.channels = []
        for channel in animation.channels:
            channel = copy.copy(channel)
            if channel.path == "translation":
                channel.values = channel.values * factors[channel.node]
            copied.channels.append(channel)
        animations.append(copied)
    return animations


def _move_roots(fitted: Asset, asset: Asset, plan: SegmentPlan, template: RestGeometry, keep_floor: bool) -> None:
    """Put the soles back on the template's floor (``keep_floor``) and scale each skeleton root's motion by its
    new height above that floor."""
    if not plan.top_joints:
        return
    fitted_geometry = rest_geometry(fitted, same_topology=template)
    up = template.up
    floor = float((template.points @ up).min())
    lift = floor - float((fitted_geometry.points @ up).min()) if keep_floor else 0.0
    world = anim.global_matrices(asset, None, np.zeros(1))[0]
    for root in plan.top_joints:
        parent = int(asset.nodes.parents[root])
        parent_linear = world[parent, :3, :3] if parent >= 0 else np.eye(3)
        local_lift = np.linalg.solve(parent_linear, lift * up)
        old_height = float(template.node_positions[root] @ up) - floor
        new_height = float(fitted_geometry.node_positions[root] @ up) + lift - floor
        motion = new_height / old_height if old_height > 0 and new_height > 0 else 1.0
        rest = asset.nodes.translation[root]
        fitted.nodes.translation[root] = rest + local_lift
        if fitted.nodes.has_matrix is not None and fitted.nodes.has_matrix[root]:
            fitted.nodes.matrix[root, :3, 3] += local_lift
        for animation in fitted.animations:
            for channel in animation.channels:
                if channel.node == root and channel.path == "translation":
                    channel.values = _root_motion(channel, rest, local_lift, motion)


def _root_motion(channel, rest: np.ndarray, lift: np.ndarray, motion: float) -> np.ndarray:
    """Keys as ``rest + lift + motion · (key - rest)`` (CUBICSPLINE tangents scale by ``motion`` alone)."""
    values = np.asarray(channel.values, dtype=np.float64)
    if channel.interpolation == "CUBICSPLINE":
        out = values * motion
        out[:, 1] = rest + lift + motion * (values[:, 1] - rest)
        return out
    return rest + lift + motion * (values - rest)
