"""Pictures of twins (``--report-png``, ``dqtool report``): tapes where measured, a miss in the miss colour,
byte-identical reruns, a cohort's pictures and contact sheet."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dqtool.individualize import fit
from dqtool.individualize.measure import rest_geometry
from dqtool.individualize.picture import MISS, marks
from dqtool.individualize.profiles import load_profile
from dqtool.individualize.sections import hull_perimeter, plane_basis
from dqtool.individualize.templates import TEMPLATES
from dqtool.io.files import load, save

pytest.importorskip("matplotlib")
ARM = load_profile("arm")
PATIENT = """\
schema: dqtool-measurements/1
subject: P-0042
measurements: {upper_arm_length: 300, forearm_length: 250, forearm_girth: 255, wrist_girth: 162}
"""


@pytest.fixture
def files(tmp_path):
    save(TEMPLATES["arm"](), tmp_path / "arm.glb")
    (tmp_path / "p.yaml").write_text(PATIENT)
    return tmp_path


def individualize(run_cli, files, *extra):
    return run_cli(
        "individualize",
        files / "arm.glb",
        files / "p.yaml",
        "-o",
        files / "twin.glb",
        "--report",
        files / "r.json",
        *extra,
    )


def miss_pixels(path) -> int:
    import matplotlib.image

    image = matplotlib.image.imread(str(path))[..., :3]
    red = np.array([int(MISS[i : i + 2], 16) / 255 for i in (1, 3, 5)])
    return int((np.abs(image - red).max(axis=-1) < 0.08).sum())


def test_each_tape_is_drawn_where_the_girth_was_measured(files, run_cli):
    assert individualize(run_cli, files)[0] == 0
    report = json.loads((files / "r.json").read_text())
    twin = rest_geometry(load(files / "twin.glb"), ARM)
    site = {r["name"]: ARM.definitions[r["name"]].site(r["side"]) for r in report["measurements"]}
    drawn = marks(twin, report["measurements"], lambda row: site[row["name"]])
    for row, polyline in drawn:
        s = site[row["name"]]
        start, end = (twin.node_positions[twin.lookup[j]] for j in (s.start, s.end))
        if s.at is None:  # a length: the segment between its joints
            assert np.allclose(polyline, [start, end])
            continue
        bone = end - start
        origin = start + s.at * bone
        assert np.abs((polyline - origin) @ (bone / np.linalg.norm(bone))).max() < 1e-9  # in the girth's plane
        flat = (polyline[:-1] - origin) @ plane_basis(bone).T
        assert hull_perimeter(flat) * twin.mm_per_unit == pytest.approx(row["achieved"], abs=0.01)


def test_report_png_is_readable_byte_identical_and_equal_to_dqtool_report(files, run_cli):
    code, _, err = individualize(run_cli, files, "--report-png")
    assert code == 0, err
    picture = (files / "twin.png").read_bytes()
    assert picture.startswith(b"\x89PNG") and b"Software" not in picture
    assert miss_pixels(files / "twin.png") == 0
    assert individualize(run_cli, files, "--report-png", files / "again.png")[0] == 0
    assert (files / "again.png").read_bytes() == picture
    code, out, err = run_cli("report", files / "r.json", "-o", files / "from-report.png")
    assert code == 0, err
    assert (files / "from-report.png").read_bytes() == picture


def test_a_missed_girth_is_drawn_in_the_miss_colour(files, run_cli, monkeypatch):
    monkeypatch.setattr(fit, "MAX_ROUNDS", 1)
    (files / "p.yaml").write_text(PATIENT.replace("wrist_girth: 162", "wrist_girth: 196"))
    code, _, _ = individualize(run_cli, files, "--report-png")
    report = json.loads((files / "r.json").read_text())
    if code == 0:
        pytest.skip("one round met every girth")
    assert [r["name"] for r in report["measurements"] if not r["within_tolerance"]] == ["wrist_girth"]
    assert miss_pixels(files / "twin.png") > 50


def test_a_cohort_draws_each_twin_and_a_contact_sheet(files, run_cli):
    (files / "c.csv").write_text("subject,upper_arm_length,wrist_girth\nA01,300,160\nA02,330,170\n")
    code, _, err = run_cli(
        "individualize", files / "arm.glb", files / "c.csv", "--out-dir", files / "out", "--report-png"
    )
    assert code == 0, err
    for name in ("A01.png", "A02.png", "contact-sheet.png"):
        assert (files / "out" / name).read_bytes().startswith(b"\x89PNG")
    code, _, err = run_cli(
        "individualize", files / "arm.glb", files / "c.csv", "--out-dir", files / "o2", "--report-png", "x.png"
    )
    assert code == 2 and "takes no file" in err


def test_dqtool_report_refuses_what_is_not_a_report(files, run_cli):
    (files / "x.json").write_text('{"a": 1}')
    code, _, err = run_cli("report", files / "x.json", "-o", files / "x.png")
    assert code == 2 and "not a dqtool individualize report" in err and not (files / "x.png").exists()
