"""Broken measurement and profile YAML files: one line naming the file, quickly, whatever the nesting or names."""

from __future__ import annotations

import pytest
from test_individualize import BOX_ARM_PROFILE

from dqtool.errors import InputError
from dqtool.individualize.profiles import load_profile, parse_profile
from dqtool.individualize.yaml_depth import MAX_DEPTH, too_deep

GOOD = "schema: dqtool-measurements/1\nunits: cm\nmeasurements:\n  upper_arm_length: 30\n"


@pytest.fixture(scope="module")
def template_arm(tmp_path_factory):
    """The built-in arm template, whose profile dqtool detects from its joint names."""
    from click.testing import CliRunner

    from dqtool.cli.main import cli

    path = tmp_path_factory.mktemp("template") / "arm.glb"
    result = CliRunner().invoke(cli, ["template", "arm", "-o", str(path)])
    assert result.exit_code == 0, result.output
    return path


def test_a_refusal_when_the_profile_was_detected_is_one_line(run_cli, template_arm, tmp_path):
    (tmp_path / "patient.yaml").write_text(GOOD.replace("units: cm", "units: furlongs"))
    code, _, err = run_cli("individualize", template_arm, tmp_path / "patient.yaml", "-o", tmp_path / "twin.glb")
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "patient.yaml" in err and "profile arm" not in err, err
    assert not (tmp_path / "twin.glb").exists()


@pytest.mark.parametrize("nested", ["[" * 5000 + "]" * 5000, "{a: " * 3000 + "1" + "}" * 3000])
def test_deep_nesting_is_refused_before_yaml_composes_it(run_cli, template_arm, tmp_path, nested):
    (tmp_path / "patient.yaml").write_text(GOOD + f"  forearm_length: {nested}\n")
    code, _, err = run_cli("individualize", template_arm, tmp_path / "patient.yaml", "-o", tmp_path / "twin.glb")
    assert code == 2 and err.strip().splitlines() == [
        f"dqtool: {tmp_path / 'patient.yaml'}: not a measurement file: nested deeper than {MAX_DEPTH} levels"
    ]


def test_nesting_counts_neither_quoted_brackets_nor_comments():
    assert not too_deep("a: '" + "[" * 100 + "'\nb: \"" + "{" * 100 + '"  # ' + "[" * 100 + "\n")
    assert too_deep("a: " + "[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))
    assert too_deep("".join(" " * (2 * i) + f"k{i}:\n" for i in range(MAX_DEPTH + 2)))


@pytest.mark.parametrize("name", ["x" * 5000, "a\x00b", "nope"])
def test_a_profile_named_by_the_measurement_file_that_is_no_profile_names_that_file(
    run_cli, template_arm, tmp_path, name
):
    (tmp_path / "patient.yaml").write_text(GOOD + f"profile: {name!r}\n".replace("\\x00", "\\0"))
    code, _, err = run_cli("individualize", template_arm, tmp_path / "patient.yaml", "-o", tmp_path / "twin.glb")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"dqtool: {tmp_path / 'patient.yaml'}: profile ") and "neither" in lines[0]
    assert len(lines[0]) < 400


def test_a_profile_side_that_is_not_a_mapping_is_named():
    text = BOX_ARM_PROFILE.replace("measurements:", "measurements:\n  odd_length: {kind: length, left: 3}", 1)
    with pytest.raises(InputError, match=r"measurement 'odd_length' \(left\): a mapping of 'from', 'to'"):
        parse_profile(text, "p.yaml")


def test_a_deeply_nested_profile_is_refused(tmp_path):
    (tmp_path / "p.yaml").write_text("schema: " + "[" * 2000 + "]" * 2000 + "\n")
    with pytest.raises(InputError, match=f"nested deeper than {MAX_DEPTH} levels"):
        load_profile(tmp_path / "p.yaml")
