"""Cohorts: ``dqtool individualize TEMPLATE COHORT --out-dir DIR``, its readers, summary, privacy and reruns."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest

from dqtool.individualize.cohort_table import read_cohort
from dqtool.individualize.profiles import load_profile
from dqtool.individualize.templates import TEMPLATES
from dqtool.io.files import save

ARM = load_profile("arm")
GOOD = """\
subject,upper_arm_length,forearm_length[cm],wrist_girth,forearm_girth
A01,300,25.0,160,255
A02,330,26.5,170,280
"""


@pytest.fixture(scope="module")
def arm_template(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("template") / "arm.glb"
    save(TEMPLATES["arm"](), path)
    return path


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def targets(cohort) -> dict[str, dict[tuple[str, str], float]]:
    return {s.subject: {(t.name, t.side): round(t.value_mm, 6) for t in s.targets} for s in cohort.subjects}


def test_a_csv_row_per_subject_with_units_from_the_header_the_row_and_the_option(tmp_path):
    text = "subject,units,upper_arm_length,forearm_length[mm],wrist_girth.left\nA01,cm,30,250,16\nA02,,300,250,160\n"
    cohort = read_cohort(write(tmp_path, "c.csv", text), ARM.known_sides(), units="mm")
    assert cohort.problems == []
    assert targets(cohort) == {
        "A01": {("upper_arm_length", "left"): 300.0, ("forearm_length", "left"): 250.0, ("wrist_girth", "left"): 160.0},
        "A02": {("upper_arm_length", "left"): 300.0, ("forearm_length", "left"): 250.0, ("wrist_girth", "left"): 160.0},
    }
    assert [s.row for s in cohort.subjects] == [2, 3]
    in_cm = read_cohort(write(tmp_path, "d.csv", "subject,upper_arm_length\nA01,30\n"), ARM.known_sides(), units="cm")
    assert targets(in_cm)["A01"] == {("upper_arm_length", "left"): 300.0}


def test_tsv_semicolons_and_empty_cells(tmp_path):
    tsv = read_cohort(write(tmp_path, "c.tsv", GOOD.replace(",", "\t")), ARM.known_sides())
    semicolons = read_cohort(write(tmp_path, "c.csv", GOOD.replace(",", ";")), ARM.known_sides())
    assert targets(tsv) == targets(semicolons) and len(tsv.subjects) == 2
    sparse = read_cohort(
        write(tmp_path, "s.csv", "subject,upper_arm_length,wrist_girth\nA01,,160\n"), ARM.known_sides()
    )
    assert targets(sparse) == {"A01": {("wrist_girth", "left"): 160.0}}


def test_every_unreadable_cell_is_reported_at_once_as_file_row_column(tmp_path):
    text = (
        "subject,upper_arm_length,forearm_length,wrist_girth\n"
        "A01,300,abc,160\n"
        ",300,250,160\n"
        "A03,-5,250,1.6e2\n"
        "A04,330,25,160\n"
        "A01,300,250,160\n"
    )
    path = write(tmp_path, "c.csv", text)
    cohort = read_cohort(path, ARM.known_sides())
    assert cohort.problems == [
        f"{path}:2:forearm_length: 'abc' is not a number",
        f"{path}:3:subject: empty: every row needs a pseudonymous subject code",
        f"{path}:4:upper_arm_length: -5 must be a positive finite number",
        f"{path}:5:forearm_length: forearm_length 25 mm: did you mean cm? (25 mm is far below the adult reference range 209.8-308 mm)",
        f"{path}:6:subject: 'A01' is given twice (first on row 2)",
    ]
    assert [s.subject for s in cohort.subjects] == []


def test_header_problems_stop_the_whole_file(tmp_path):
    path = write(
        tmp_path, "c.csv", "subject,uper_arm_length,thigh_girth,date_of_birth,wrist_girth[yd]\nA01,300,1,2,3\n"
    )
    cohort = read_cohort(path, ARM.known_sides())
    assert cohort.fatal
    assert cohort.problems == [
        f"{path}:1:uper_arm_length: uper_arm_length: unknown measurement; did you mean upper_arm_length?",
        f"{path}:1:thigh_girth: thigh_girth: the profile does not define this measurement (it defines: "
        "upper_arm_length, forearm_length, hand_length, upper_arm_girth, forearm_girth, wrist_girth)",
        f"{path}:1:date_of_birth: identifying data is refused: drop the column (use a pseudonymous subject code)",
        f"{path}:1:wrist_girth[yd]: units 'yd' is not known (use one of mm, cm, m, in)",
        f"{path}:1: no measurement column",
    ]


def test_a_yaml_list_of_subjects(tmp_path):
    text = (
        "- subject: A01\n  measurements: {upper_arm_length: 300, wrist_girth: 160}\n"
        "- subject: A02\n  units: cm\n  measurements: {upper_arm_length: 33}\n"
        "  suppress: {sides:upper_arm_length: a test}\n"
    )
    cohort = read_cohort(write(tmp_path, "c.yaml", text), ARM.known_sides())
    assert cohort.problems == []
    assert targets(cohort) == {
        "A01": {("upper_arm_length", "left"): 300.0, ("wrist_girth", "left"): 160.0},
        "A02": {("upper_arm_length", "left"): 330.0},
    }
    assert cohort.subjects[1].suppressions[0]["reason"] == "a test" and cohort.subjects[1].row == 3


def test_an_xlsx_sheet(tmp_path):
    openpyxl = pytest.importorskip("openpyxl")
    book = openpyxl.Workbook()
    sheet = book.active
    for row in csv.reader(GOOD.splitlines()):
        sheet.append([float(c) if c.replace(".", "").isdigit() else c for c in row])
    book.save(tmp_path / "c.xlsx")
    from_xlsx = read_cohort(tmp_path / "c.xlsx", ARM.known_sides())
    from_csv = read_cohort(write(tmp_path, "c.csv", GOOD), ARM.known_sides())
    assert from_xlsx.problems == [] and targets(from_xlsx) == targets(from_csv)


def test_the_cohort_command_writes_twins_reports_and_a_summary(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "c.csv", GOOD)
    code, out, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out", "--jobs", "1")
    assert code == 0, err
    files = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert files == ["A01.glb", "A01.report.json", "A02.glb", "A02.report.json", "summary.csv"]
    report = json.loads((tmp_path / "out" / "A02.report.json").read_text())
    assert report["subject"] == "A02" and report["measurements_file"]["row"] == 3
    assert report["output"]["sha256"] == hashlib.sha256((tmp_path / "out" / "A02.glb").read_bytes()).hexdigest()
    rows = list(csv.DictReader((tmp_path / "out" / "summary.csv").open()))
    assert [(r["subject"], r["row"], r["pass"]) for r in rows] == [("A01", "2", "yes"), ("A02", "3", "yes")]
    assert abs(float(rows[1]["forearm_length.left.residual_mm"])) < 1.0
    assert "A01" in out and "A02" in out


def test_unreadable_rows_stop_the_command_unless_keep_going(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "c.csv", GOOD + "A03,abc,25,160,255\n")
    code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out")
    assert code == 2
    assert err.splitlines() == [
        f"dqtool: {cohort}:4:upper_arm_length: 'abc' is not a number",
        f"dqtool: {cohort}: pass --keep-going to fit the other rows",
    ]
    assert not (tmp_path / "out").exists()
    code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out", "--keep-going")
    assert code == 2 and f"{cohort}:4:upper_arm_length: 'abc' is not a number" in err
    summary = (tmp_path / "out" / "summary.csv").read_text().splitlines()
    assert [line.split(",")[:3] for line in summary[1:]] == [["A01", "2", "yes"], ["A02", "3", "yes"]]
    assert not (tmp_path / "out" / "A03.glb").exists()


def test_plausibility_warnings_name_the_cohort_columns(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "c.csv", GOOD + "A03,300,25,250,240\n")
    code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out", "--jobs", "1")
    assert code == 0, err
    assert (
        f"dqtool: warning: {cohort}:4: wrist_girth (left) 250.0 mm (column wrist_girth) is not smaller than "
        "forearm_girth (left) 240.0 mm (column forearm_girth)"
    ) in err
    report = json.loads((tmp_path / "out" / "A03.report.json").read_text())
    assert any("column wrist_girth" in w for w in report["warnings"])


def test_a_subject_that_misses_gives_exit_code_1_and_no_in_the_summary(run_cli, arm_template, tmp_path, monkeypatch):
    from dqtool.individualize import fit

    monkeypatch.setattr(fit, "MAX_ROUNDS", 1)  # one round cannot meet a girth far from the template's
    cohort = write(tmp_path, "c.csv", "subject,wrist_girth\nA01,195\n")
    code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out", "--jobs", "1")
    (row,) = csv.DictReader((tmp_path / "out" / "summary.csv").open())
    if row["pass"] == "yes":
        pytest.skip("one round met the girth on this template")
    assert code == 1 and row["misses"] == "wrist_girth.left"
    assert f"{tmp_path / 'out' / 'A01.glb'}: 1 measurement(s) outside tolerance: wrist_girth (left)" in err


def test_the_subject_code_and_the_file_names_stay_out_of_the_twins_unless_embedded(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "secret-cohort.csv", "subject,upper_arm_length,wrist_girth\nZQX-7731,301.7,163.9\n")
    code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / "out")
    assert code == 0, err
    twin = (tmp_path / "out" / "ZQX-7731.glb").read_bytes()
    document = twin[20 : 20 + int.from_bytes(twin[12:16], "little")].decode()  # the GLB's JSON chunk
    for needle in ("ZQX-7731", "secret-cohort", "subject", "wrist_girth", "301.7", "163.9"):
        assert needle not in document
    assert b"ZQX-7731" not in twin and b"secret-cohort" not in twin
    assert b"ZQX-7731" in (tmp_path / "out" / "ZQX-7731.report.json").read_bytes()
    code, _, _ = run_cli(
        "individualize", arm_template, cohort, "--out-dir", tmp_path / "embedded", "--embed-measurements"
    )
    assert code == 0 and b"ZQX-7731" in (tmp_path / "embedded" / "ZQX-7731.glb").read_bytes()


def test_outputs_are_byte_identical_across_reruns_and_jobs(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "c.csv", GOOD + "A03,310,25.5,165,262\n")
    digests = []
    for name, jobs in (("one", "1"), ("two", "2"), ("again", "2")):
        code, _, err = run_cli("individualize", arm_template, cohort, "--out-dir", tmp_path / name, "--jobs", jobs)
        assert code == 0, err
        folder = tmp_path / name
        digests.append(
            {
                p.name: hashlib.sha256(p.read_bytes().replace(str(folder).encode(), b"DIR")).hexdigest()
                for p in folder.iterdir()
            }
        )
    assert digests[0] == digests[1] == digests[2] and len(digests[0]) == 7


def test_measure_writes_the_cohort_layout_that_individualize_reads(run_cli, arm_template, tmp_path):
    code, out, _ = run_cli("measure", arm_template, "--format", "csv", "--units", "cm")
    assert code == 0
    header, row = out.splitlines()
    assert header.startswith("subject,units,upper_arm_length.left,")
    assert row.startswith("arm,cm,")
    code, _, _ = run_cli("measure", arm_template, "-o", tmp_path / "m.csv")
    assert code == 0
    cohort = read_cohort(tmp_path / "m.csv", ARM.known_sides())
    assert cohort.problems == [] and len(cohort.subjects[0].targets) == 6


def test_a_cohort_needs_out_dir_and_a_single_file_refuses_it(run_cli, arm_template, tmp_path):
    cohort = write(tmp_path, "c.csv", GOOD)
    code, _, err = run_cli("individualize", arm_template, cohort, "-o", tmp_path / "t.glb")
    assert code == 2 and "is a cohort: give --out-dir DIR" in err
    single = write(tmp_path, "p.yaml", "schema: dqtool-measurements/1\nmeasurements: {upper_arm_length: 300}\n")
    code, _, err = run_cli("individualize", arm_template, single, "--out-dir", tmp_path / "o")
    assert code == 2 and "give -o OUT" in err
