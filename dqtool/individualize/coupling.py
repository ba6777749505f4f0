"""Which girths' tape loops follow which radial factors: the coupling of girths through the skin weights.

A girth's tape loop is made of the mesh vertices its cross-section crosses (:func:`.sections.tape_vertices`).
Each such vertex moves by its skin-weighted blend of joint maps (:mod:`.deform`); a joint with a radial profile
scales the vertex round its bone by the profile's value at the vertex's place along the bone, a piecewise-linear
blend of the girth values it passes through.  So the share of a vertex's radial scaling that girth ``g``'s value
drives is ``Σ_slots w · hat_g(t)``, and averaged over girth ``i``'s tape vertices it is ``shares[i, g]``.

On an ordinary rig each tape loop follows its own girth (``shares`` nearly the identity); on a character whose
cloth weights are smoothed across the crotch, each thigh's loop follows both thighs nearly equally and the two
girths must be solved together.  The shares are the fit's first estimate of the girths' Jacobian
(:mod:`.solve`), and they name the geometry that limits a girth the fit cannot reach.
"""

from __future__ import annotations

import numpy as np

from ..model import Asset
from ..skinning.pipeline import skinned_primitives
from . import sections
from .deform import SkinModel
from .measure import RestGeometry
from .segments import Goal

COUPLED = 0.03
"""A share above this couples two girths (their values are solved together)."""


def radial_shares(asset: Asset, geometry: RestGeometry, models: dict[int, SkinModel], girths: list[Goal]) -> np.ndarray:
    """``(G, G)`` float64: ``shares[i, g]``, the mean share of girth ``i``'s tape vertices' radial scaling that
    girth ``g``'s value drives (rows sum to at most 1; the rest follows joints without a girth)."""
    bind, skin_of, joints, weights = _skinning(asset, geometry)
    shares = np.zeros((len(girths), len(girths)))
    for i, goal in enumerate(girths):
        tape = _tape(geometry, goal)
        if not len(tape):
            continue
        for skin_index, model in models.items():
            mine = tape[skin_of[tape] == skin_index]
            for j, knots in model.knots.items():
                for slot in range(joints.shape[1]):
                    hits = mine[(joints[mine, slot] == j) & (weights[mine, slot] > 0)]
                    if not len(hits):
                        continue
                    t = (bind[hits] - model.positions[j]) @ model.axis[j] / model.length[j]
                    for k, g in enumerate(knots.goal):
                        hat = np.interp(t, knots.t, np.eye(len(knots.t))[k])
                        shares[i, g] += float((weights[hits, slot] * hat).sum()) / len(tape)
    return shares


def _tape(geometry: RestGeometry, goal: Goal) -> np.ndarray:
    start, end = geometry.node_positions[list(goal.nodes)]
    bone = end - start
    if not np.linalg.norm(bone):
        return np.zeros(0, dtype=np.int64)
    return sections.tape_vertices(geometry.points, geometry.triangles, start + goal.at * bone, bone)


def _skinning(asset: Asset, geometry: RestGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per point of ``geometry``: bind-space position ``(N, 3)``, skin ``(N,)``, skin-joint index per slot
    ``(N, S)`` and normalised weight ``(N, S)``, in the order :func:`.measure.rest_geometry` welds them."""
    bind, skin_of, joints, weights = [], [], [], []
    width = max(p.joints.shape[1] for _, _, p in skinned_primitives(asset))
    for instance, _, primitive in skinned_primitives(asset):
        count = primitive.vertex_count
        w = np.zeros((count, width))
        j = np.zeros((count, width), dtype=np.int64)
        w[:, : primitive.weights.shape[1]] = primitive.weights
        j[:, : primitive.joints.shape[1]] = primitive.joints
        total = w.sum(axis=1, keepdims=True)
        weights.append(np.divide(w, total, out=np.zeros_like(w), where=total > 0))
        joints.append(j)
        bind.append(np.asarray(primitive.positions, dtype=np.float64))
        skin_of.append(np.full(count, instance.skin, dtype=np.int64))
    kept = geometry.kept
    return (
        np.concatenate(bind)[kept],
        np.concatenate(skin_of)[kept],
        np.concatenate(joints)[kept],
        np.concatenate(weights)[kept],
    )


def limiting_geometry(goal_index: int, girths: list[Goal], shares: np.ndarray) -> str:
    """Why girth ``goal_index`` may not be reachable, from its tape loop's shares: the other girths its loop
    follows, or how little of it follows any girth."""
    row = shares[goal_index]
    own = row[goal_index]
    others = [(row[g], girths[g]) for g in np.argsort(-row) if g != goal_index and row[g] > COUPLED]
    if others:
        listed = ", ".join(f"{share:.0%} {other.label}'s" for share, other in others)
        return (
            f"its tape loop follows its own girth's radial scaling {own:.0%} and {listed}: the skin weights tie "
            "these girths together, so the mesh limits how far they can be set apart"
        )
    if own < 0.5:
        return (
            f"only {own:.0%} of its tape loop's radial scaling follows its bone's joints (the rest follows joints "
            "without a girth): the skin weights round the tape limit it"
        )
    return ""
