"""``dqtool validate`` settings: pyproject.toml / dqtool.toml found by walking up from the asset, per-file ignores,
severity overrides, command-line precedence, errors naming the file and line, --show-config; the finding cap."""

from __future__ import annotations

import json
import shutil
import time

import pytest
from conftest import SHARED_ASSETS

from dqtool.rig.config import ConfigError, find_config, glob_regex, resolve
from dqtool.rig.rules import all_rules
from dqtool.rig.validate import validate
from fixtures import big

RIGGED_FIGURE = SHARED_ASSETS / "gltf" / "RiggedFigure" / "RiggedFigure.glb"
RULES = {rule.code: rule for rule in all_rules()}


@pytest.fixture
def project(tmp_path):
    """A project folder: ``a/RiggedFigure.glb`` and ``b/deep/RiggedFigure.glb``, no configuration yet."""
    for folder in ("a", "b/deep"):
        (tmp_path / folder).mkdir(parents=True)
        shutil.copy(RIGGED_FIGURE, tmp_path / folder / "RiggedFigure.glb")
    return tmp_path


def report(run_cli, asset, *args):
    code, out, err = run_cli("validate", asset, "--format", "json", "--select", "DQ", *args)
    assert code in (0, 1), err
    return json.loads(out)


def found(data) -> set[str]:
    return {f["code"] for f in data["findings"]}


def test_ignore_and_per_file_ignores_silence_exactly_what_they_name(project, run_cli):
    a, b = project / "a" / "RiggedFigure.glb", project / "b" / "deep" / "RiggedFigure.glb"
    before = found(report(run_cli, a))
    assert {"DQ001", "DQ003", "DQ009"} <= before
    (project / "pyproject.toml").write_text(
        '[project]\nname = "assets"\n\n[tool.dqtool.validate]\nignore = ["DQ009"]\n\n'
        '[tool.dqtool.validate.per-file-ignores]\n"b/**/*.glb" = ["DQ001"]\n',
        encoding="utf-8",
    )
    assert found(report(run_cli, a)) == before - {"DQ009"}
    assert found(report(run_cli, b)) == before - {"DQ009", "DQ001"}
    assert found(report(run_cli, a, "--isolated")) == before


def test_a_nearer_dqtool_toml_wins_and_severity_overrides_apply(project, run_cli):
    (project / "pyproject.toml").write_text('[tool.dqtool.validate]\nignore = ["DQ0"]\n', encoding="utf-8")
    (project / "b" / "dqtool.toml").write_text(
        '[validate]\nselect = ["DQ001", "DQ009"]\nseverity = { DQ001 = "warning" }\n', encoding="utf-8"
    )
    b = project / "b" / "deep" / "RiggedFigure.glb"
    assert find_config(b) == project / "b" / "dqtool.toml"
    code, out, _ = run_cli("validate", b, "--format", "json")
    data = json.loads(out)
    assert found(data) == {"DQ001", "DQ009"}
    assert {f["severity"] for f in data["findings"] if f["code"] == "DQ001"} == {"warning"}
    assert code == 0, "the only error was made a warning"
    assert found(report(run_cli, project / "a" / "RiggedFigure.glb")) == set(), "pyproject.toml ignores DQ0*"


def test_the_command_line_wins(project, run_cli):
    (project / "pyproject.toml").write_text(
        '[tool.dqtool.validate]\nselect = ["DQ009"]\naxis = "+x"\nmax-findings-per-rule = 1\n', encoding="utf-8"
    )
    a = project / "a" / "RiggedFigure.glb"
    data = report(run_cli, a, "--axis", "+y")
    assert data["axis"] == "+y" and data["max_findings_per_rule"] == 1
    assert {r["code"] for r in data["rules"]} == {r.code for r in all_rules()}, "--select DQ replaced select"
    code, out, _ = run_cli("validate", a, "--format", "json")
    assert json.loads(out)["axis"] == "+x" and found(json.loads(out)) == {"DQ009"}


@pytest.mark.parametrize(
    "text, line, words",
    [
        ('[project]\nname = "x"\n\n[tool.dqtool.validate]\nignore = ["DQ011"]\nselct = ["DQ001"]\n', 6, "'selct'"),
        ('[tool.dqtool.validate]\nselect = [\n  "DQ001",\n  "DQ0011",\n]\n', 4, "'DQ0011'"),
        ('[tool.dqtool.validate]\n\n[tool.dqtool.validate.per-file-ignores]\n"*.glb" = ["DQ11"]\n', 4, "'DQ11'"),
        ('[tool.dqtool.validate]\nseverity = { DQ001 = "fatal" }\n', 2, "'fatal'"),
        ("[tool.dqtool.validate]\ntolerance = 400\n", 2, "tolerance"),
        ('[tool.dqtool.validate]\nselect = ["DQ001"\n', 2, "not valid TOML"),
    ],
)
def test_a_wrong_configuration_is_exit_2_naming_the_file_and_line(project, run_cli, text, line, words):
    config = project / "pyproject.toml"
    config.write_text(text, encoding="utf-8")
    code, out, err = run_cli("validate", project / "a" / "RiggedFigure.glb")
    assert code == 2 and out == ""
    assert f"{config}:{line}:" in err and words in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_config_file_option_and_show_config(project, run_cli, tmp_path):
    elsewhere = tmp_path / "ci.toml"
    elsewhere.write_text('[validate]\nignore = ["DQ010"]\ntolerance = 20\n', encoding="utf-8")
    (project / "pyproject.toml").write_text('[tool.dqtool.validate]\nignore = ["DQ009"]\n', encoding="utf-8")
    a = project / "a" / "RiggedFigure.glb"
    code, out, _ = run_cli("validate", a, "--config", elsewhere, "--show-config", "--ignore", "DQ005")
    assert code == 0
    assert f"{a}: from {elsewhere}" in out
    assert 'ignore                = ["DQ010", "DQ005"]  (command line)' in out
    assert f"tolerance             = 20  ({elsewhere}:3)" in out
    assert 'axis                  = "auto"  (default)' in out
    code, out, _ = run_cli("validate", a, "--show-config", "--format", "json")
    data = json.loads(out)
    assert data["config"] == str(project / "pyproject.toml")
    assert data["settings"]["ignore"] == {"value": ["DQ009"], "source": f"{project / 'pyproject.toml'}:2"}


def test_resolve_checks_command_line_codes():
    with pytest.raises(Exception, match="no rule matches 'DQ999'"):
        resolve("x.glb", RULES, {"ignore": "DQ999"}, isolated=True)
    with pytest.raises(ConfigError):
        raise ConfigError("x", "f.toml", 3)


@pytest.mark.parametrize(
    "glob, path, matches",
    [
        ("*.glb", "a/b/c.glb", True),  # no slash: the file name
        ("robots/*.glb", "robots/x.glb", True),
        ("robots/*.glb", "robots/deep/x.glb", False),
        ("robots/**/*.glb", "robots/deep/x.glb", True),
        ("robots/**/*.glb", "robots/x.glb", True),
        ("char?.usd[ac]", "chara.usda", True),
    ],
)
def test_globs(glob, path, matches):
    subject = path if "/" in glob else path.rsplit("/", 1)[-1]
    assert bool(glob_regex(glob).fullmatch(subject)) is matches


# --- the cap -------------------------------------------------------------------------------------------------------


def broken_star(joints: int):
    """A star skin whose children lost their root: two DQ012 findings per child (no common root, skeleton)."""
    asset = big.star_asset(joints)
    asset.nodes.parents[1:joints] = -1
    asset.skins[0].skeleton = 0
    return asset


def test_repeated_findings_are_capped_and_counted():
    asset = broken_star(2_000)
    full = validate(asset, rules=RULES, select="DQ012")
    capped = validate(asset, rules=RULES, select="DQ012", max_findings_per_rule=10)
    assert len(full.findings) == 2 * 1_999
    assert capped.findings == full.findings[:10]
    assert capped.omitted == {"DQ012": 2 * 1_999 - 10}
    assert capped.count("error") == full.count("error") and capped.exit_code == 1


def test_capped_text_json_and_junit_say_how_many_more(tmp_path, run_cli):
    path = big._write(broken_star(200), tmp_path / "broken.glb")
    code, out, _ = run_cli("validate", path, "--select", "DQ012", "--isolated")
    assert code == 1
    assert out.count(" DQ012 error ") == 10 and "DQ012 ... and 388 more" in out
    code, out, _ = run_cli("validate", path, "--select", "DQ012", "--format", "json", "--max-findings-per-rule", "3")
    data = json.loads(out)
    assert len(data["findings"]) == 3 and data["omitted"] == {"DQ012": 395} and data["summary"]["error"] == 398
    code, out, _ = run_cli("validate", path, "--select", "DQ012", "--format", "junit")
    assert "... and 388 more" in out
    code, out, _ = run_cli("validate", path, "--select", "DQ012", "--format", "json", "--max-findings-per-rule", "0")
    assert len(json.loads(out)["findings"]) == 398


def test_the_50000_joint_broken_skin_validates_fast_and_capped(tmp_path, run_cli):
    path = big._write(broken_star(50_000), tmp_path / "broken.glb")
    small = big._write(broken_star(500), tmp_path / "small.glb")
    run_cli("validate", small, "--isolated", "--format", "json")  # imports and first-call costs out of the timing
    start = time.process_time()  # CPU time: the shared machine's load stretches wall time, not this
    code, out, _ = run_cli("validate", path, "--isolated", "--format", "json")
    seconds = time.process_time() - start
    data = json.loads(out)
    assert code == 1 and data["omitted"]["DQ012"] == 2 * 49_999 - 10
    assert len(data["findings"]) <= 10 * len(data["rules"])
    assert seconds < 3, f"{seconds:.1f} s of CPU (under 2 s on an idle machine)"


def test_ignore_dq011_and_per_file_ignores_silence_exactly_the_named_files(tmp_path, run_cli):
    """The issue's case: bind-pose warnings (RobotExpressive's IK targets) silenced where the repository says."""
    from broken_rigs import moved_bind_pose, shuffled_joints

    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    (tmp_path / "robots").mkdir()
    (tmp_path / "humans").mkdir()
    broken = shuffled_joints(moved_bind_pose(bent_cylinder()))  # DQ011 warning, DQ001/DQ002 errors
    for path in (tmp_path / "robots" / "robot.glb", tmp_path / "humans" / "human.glb"):
        write_gltf(broken, path)
    robot, human = tmp_path / "robots" / "robot.glb", tmp_path / "humans" / "human.glb"
    before = found(report(run_cli, robot, "--isolated"))
    assert {"DQ001", "DQ002", "DQ011"} <= before
    config = tmp_path / "pyproject.toml"
    config.write_text('[tool.dqtool.validate]\nignore = ["DQ011"]\n', encoding="utf-8")
    assert found(report(run_cli, robot)) == found(report(run_cli, human)) == before - {"DQ011"}
    config.write_text(
        '[tool.dqtool.validate]\nignore = ["DQ011"]\n\n[tool.dqtool.validate.per-file-ignores]\n'
        '"robots/*.glb" = ["DQ001", "DQ002"]\n',
        encoding="utf-8",
    )
    assert found(report(run_cli, robot)) == before - {"DQ011", "DQ001", "DQ002"}
    assert found(report(run_cli, human)) == before - {"DQ011"}
    config.write_text('[tool.dqtool.validate]\nignore = ["DQ011", "DQ11"]\n', encoding="utf-8")
    code, out, err = run_cli("validate", robot)
    assert code == 2 and out == "" and f"{config}:2: no rule matches 'DQ11'" in err
