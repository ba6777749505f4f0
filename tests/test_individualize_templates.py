"""Twins of the built-in templates and of a Mixamo-named character: accurate from the 5th-percentile woman to the
95th-percentile man, valid rigs that pose, bake and walk without sliding."""

from __future__ import annotations

import numpy as np
import pytest
from gltf_validator import errors, validate_many, validator_available

from dqtool import animation as anim
from dqtool.individualize.fit import Request, individualize
from dqtool.individualize.measure import measure
from dqtool.individualize.profiles import detect_profile, load_profile
from dqtool.individualize.reference import percentile_targets
from dqtool.individualize.report import tolerance_mm
from dqtool.individualize.templates import TEMPLATES
from dqtool.io.files import save
from dqtool.rig.validate import validate
from dqtool.skinning.pipeline import pose_asset
from fixtures.mixamo import mixamo_character

SUBJECTS = (("female", "p5"), ("male", "p95"))


@pytest.fixture(scope="module")
def rigs():
    out = {name: (build(), load_profile(name)) for name, build in TEMPLATES.items()}
    out["mixamo"] = (mixamo_character(), load_profile("mixamo"))
    return out


@pytest.fixture(scope="module")
def twins(rigs):
    """(rig, subject) -> (template, profile, twin, result)."""
    out = {}
    for name, (asset, profile) in rigs.items():
        for sex, percentile in SUBJECTS:
            targets = percentile_targets(sex, percentile)
            requests = [Request(n, "both", targets[n]) for n in profile.definitions if n in targets]
            twin, result = individualize(asset, profile, requests)
            out[name, f"{sex} {percentile}"] = (asset, profile, twin, result)
    return out


def test_every_rig_is_detected_as_its_profile(rigs):
    for name, (asset, _) in rigs.items():
        assert detect_profile(asset)[0].name == name


def test_remeasured_twins_meet_every_tolerance(twins):
    for key, (_, profile, twin, result) in twins.items():
        remeasured = {(m.name, m.side): m.value_mm for m in measure(twin, profile)}
        assert len(result.goals) >= len(profile.definitions), key
        for goal in result.goals:
            residual = remeasured[goal.name, goal.side] - goal.target_mm
            assert abs(residual) <= tolerance_mm(goal.kind, goal.target_mm), (key, goal.label, residual)


def test_twins_stay_valid_rigs(twins):
    for key, (template, _, twin, _) in twins.items():
        before = {(f.code, f.severity) for f in validate(template).findings}
        after = {(f.code, f.severity) for f in validate(twin).findings}
        assert after <= before, (key, after - before)
        posed = pose_asset(twin, "dqs-bc", 0, np.linspace(0.0, twin.animations[0].end, 5))
        assert all(np.isfinite(p.deformed.positions).all() for p in posed), key


@pytest.mark.skipif(not validator_available(), reason="node or gltf-validator not installed")
def test_twins_pass_the_khronos_validator(twins, tmp_path):
    paths = []
    for (name, subject), (_, _, twin, _) in twins.items():
        paths.append(tmp_path / f"{name}-{subject.replace(' ', '-')}.glb")
        save(twin, paths[-1])
    for path, report in zip(paths, validate_many(paths)):
        assert not errors(report), (path.name, errors(report)[:3])


def test_the_walk_does_not_slide_on_longer_legs(twins):
    template, _, twin, _ = twins["human", "male p95"]
    foot = template.nodes.names.index("ankle_l")
    times = np.linspace(template.animations[0].start, template.animations[0].end, 31)
    before = anim.global_matrices(template, 0, times)[:, foot, :3, 3]
    after = anim.global_matrices(twin, 0, times)[:, foot, :3, 3]
    rest = anim.global_matrices(template, None, np.zeros(1))[0]
    rest_twin = anim.global_matrices(twin, None, np.zeros(1))[0]
    hip, ankle = template.nodes.names.index("hip_l"), template.nodes.names.index("ankle_l")
    leg_scale = np.linalg.norm(rest_twin[hip, :3, 3] - rest_twin[ankle, :3, 3]) / np.linalg.norm(
        rest[hip, :3, 3] - rest[ankle, :3, 3]
    )
    stride_before = np.ptp(before[:, 2])
    stride_after = np.ptp(after[:, 2])
    assert stride_before > 0.05
    assert stride_after / stride_before == pytest.approx(leg_scale, rel=0.03)


def test_the_soles_stay_on_the_floor(twins):
    for key in (("human", "female p5"), ("human", "male p95"), ("mixamo", "female p5")):
        template, profile, twin, _ = twins[key]
        from dqtool.individualize.measure import rest_geometry

        floor_before = (rest_geometry(template).points @ [0.0, 1.0, 0.0]).min()
        floor_after = (rest_geometry(twin).points @ [0.0, 1.0, 0.0]).min()
        assert floor_after == pytest.approx(floor_before, abs=1e-4), key
