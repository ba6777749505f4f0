"""Girths whose tape loops interact are solved together: the clothed Mixamo fixture (thigh weights smoothed
across the crotch, as loose cloth leaves them) stalled when each girth was corrected on its own."""

from __future__ import annotations

import numpy as np
import pytest

from dqtool.individualize import coupling, fit, solve
from dqtool.individualize.fit import Request, individualize
from dqtool.individualize.measure import measure, rest_geometry
from dqtool.individualize.profiles import load_profile
from dqtool.individualize.reference import percentile_targets
from dqtool.individualize.report import tolerance_mm
from fixtures.mixamo import clothed_mixamo_character, mixamo_character

MIXAMO = load_profile("mixamo")


@pytest.fixture(scope="module")
def clothed():
    return clothed_mixamo_character()


def large_subject(thigh_left: float, thigh_right: float) -> list[Request]:
    targets = percentile_targets("male", "p99")
    requests = [Request(n, "both", v) for n, v in targets.items() if n in MIXAMO.definitions and n != "thigh_girth"]
    return requests + [Request("thigh_girth", "left", thigh_left), Request("thigh_girth", "right", thigh_right)]


def misses(twin, requests) -> list[str]:
    remeasured = {(m.name, m.side): m.value_mm for m in measure(twin, MIXAMO)}
    out = []
    for r in requests:
        for side in ("left", "right") if r.side == "both" and (r.name, "left") in remeasured else (r.side,):
            value = remeasured[(r.name, side)]
            kind = MIXAMO.definitions[r.name].kind
            if abs(value - r.value_mm) > tolerance_mm(kind, r.value_mm):
                out.append(f"{r.name} ({side}) {value:.1f} of {r.value_mm:.1f}")
    return out


def test_the_clothed_thighs_are_coupled_and_the_plain_ones_are_not(clothed):
    requests = large_subject(774, 762)
    for asset, coupled in ((mixamo_character(), False), (clothed, True)):
        geometry = rest_geometry(asset, MIXAMO)
        goals = fit.resolve_goals(asset, MIXAMO, requests, geometry)
        girths = [g for g in goals if g.kind == "girth"]
        plan = fit.plan_segments(asset, [g for g in goals if g.kind in ("length", "extent")], set())
        models = {0: fit.skin_model(asset, 0, plan, girths)}
        shares = coupling.radial_shares(asset, geometry, models, girths)
        off = shares - np.diag(np.diag(shares))
        thighs = [i for i, g in enumerate(girths) if g.name == "thigh_girth"]
        assert (off[np.ix_(thighs, thighs)].max() > 0.2) == coupled
        if not coupled:
            assert off.max() < coupling.COUPLED


@pytest.mark.parametrize("prefix", ["mixamorig:", ""])  # as Mixamo exports and as Ready Player Me names joints
def test_a_large_subject_on_the_clothed_character_meets_every_girth(prefix, clothed):
    requests = large_subject(774, 762)
    asset = clothed if prefix else clothed_mixamo_character(prefix=prefix)
    twin, result = individualize(asset, MIXAMO, requests)
    assert misses(twin, requests) == []
    assert result.rounds < 15 and not [w for w in result.warnings if "tape loop" in w]


def test_the_soldier_stall_is_reproduced_by_one_girth_at_a_time_and_gone_with_the_joint_solve(clothed, monkeypatch):
    requests = large_subject(660, 650)
    twin, _ = individualize(clothed, MIXAMO, requests)
    assert misses(twin, requests) == []

    def one_at_a_time(shares, unknowns, threshold):
        return np.eye(unknowns), np.eye(unknowns, dtype=bool)  # every girth corrected on its own

    monkeypatch.setattr(fit, "coupled_start", one_at_a_time)
    stalled, result = individualize(clothed, MIXAMO, requests)
    assert result.rounds == fit.MAX_ROUNDS
    assert [m.split(" ")[:2] for m in misses(stalled, requests)] == [["thigh_girth", "(right)"]]


def test_a_difference_the_mesh_cannot_make_is_a_compromise_and_the_report_names_the_geometry(clothed):
    requests = [Request("thigh_girth", "left", 800), Request("thigh_girth", "right", 640)]
    twin, result = individualize(clothed, MIXAMO, requests)
    left, right = result.achieved_mm
    assert 640 < right < left < 800  # set apart as far as the weights allow, neither run away
    limits = [w for w in result.warnings if "tape loop" in w]
    assert limits and "thigh_girth (left)'s" in limits[-1] and limits[-1].startswith("thigh_girth (right)")


def test_the_solver_is_the_plain_secant_on_uncoupled_values():
    secant = solve.CoupledSecant(np.eye(2), np.eye(2, dtype=bool))
    first = secant.step(np.zeros(2), np.array([0.1, -0.2]))
    assert first == pytest.approx([-0.1, 0.2])
    second = secant.step(first, np.array([0.05, -0.05]))  # slopes 0.5 and 0.75
    assert second == pytest.approx([-0.1 - 0.05 / 0.5, 0.2 + 0.05 / 0.75])
