"""Eight women of ANSUR II's percentiles (fixtures/cohorts.py) fitted to the human template in one command: each
twin within tolerance, the same as eight single runs, the same from a ``[cm]``-headed copy."""

from __future__ import annotations

import json

import pytest

from dqtool.individualize.templates import TEMPLATES
from dqtool.io.files import save
from fixtures.cohorts import ansur_women, write_csv

pytestmark = pytest.mark.slow


def yaml_for(subject: dict) -> str:
    lines = ["schema: dqtool-measurements/1", f"subject: {subject['subject']}", "measurements:"]
    names = dict.fromkeys(k.split(".")[0] for k in subject if k != "subject")
    for name in names:
        if name in subject:
            lines.append(f"  {name}: {subject[name]}")
        else:
            lines.append(f"  {name}: {{left: {subject[name + '.left']}, right: {subject[name + '.right']}}}")
    return "\n".join(lines) + "\n"


def test_eight_ansur_women_in_one_command_equal_eight_single_runs(run_cli, tmp_path):
    save(TEMPLATES["human"](), tmp_path / "human.glb")
    women = ansur_women()
    write_csv(tmp_path / "women.csv", women)
    write_csv(tmp_path / "women_cm.csv", women, unit="cm")
    code, _, err = run_cli(
        "individualize", tmp_path / "human.glb", tmp_path / "women.csv", "--out-dir", tmp_path / "mm", "--jobs", "2"
    )
    assert code == 0, err
    code, _, err = run_cli(
        "individualize", tmp_path / "human.glb", tmp_path / "women_cm.csv", "--out-dir", tmp_path / "cm", "--jobs", "1"
    )
    assert code == 0, err
    summary = (tmp_path / "mm" / "summary.csv").read_text().splitlines()
    assert len(summary) == 9 and all(line.split(",")[2] == "yes" for line in summary[1:])
    for woman in women:
        code_name = woman["subject"]
        cohort = json.loads((tmp_path / "mm" / f"{code_name}.report.json").read_text())
        in_cm = json.loads((tmp_path / "cm" / f"{code_name}.report.json").read_text())
        assert len(cohort["measurements"]) == 23 and all(r["within_tolerance"] for r in cohort["measurements"])
        for a, b in zip(cohort["measurements"], in_cm["measurements"]):
            assert (a["name"], a["side"]) == (b["name"], b["side"])
            assert a["target"] == pytest.approx(b["target"], abs=1e-3)
            assert a["achieved"] == pytest.approx(b["achieved"], abs=0.05)

        (tmp_path / f"{code_name}.yaml").write_text(yaml_for(woman))
        twin, report = tmp_path / f"{code_name}.glb", tmp_path / f"{code_name}.report.json"
        code, _, err = run_cli(
            "individualize", tmp_path / "human.glb", tmp_path / f"{code_name}.yaml", "-o", twin, "--report", report
        )
        assert code == 0, err
        single = json.loads(report.read_text())
        for key in ("subject", "template", "profile", "units", "measurements", "fit", "allow_outside_reference"):
            assert single[key] == cohort[key], key
        assert single["output"]["sha256"] == cohort["output"]["sha256"]
        assert twin.read_bytes() == (tmp_path / "mm" / f"{code_name}.glb").read_bytes()
        assert len(single["warnings"]) == len(cohort["warnings"])
