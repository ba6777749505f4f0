"""The rules package: one module per family, each rule's metadata beside its check, the docs generated from them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dqtool import plugins
from dqtool.rig import rules
from dqtool.rig.rules.docs import BEGIN, END, current_reference, reference, replace_reference

ROOT = Path(__file__).resolve().parent.parent
VALIDATE_DOC = ROOT / "docs" / "validate.md"


def test_docs_validate_md_holds_the_reference_generated_from_the_rules():
    document = VALIDATE_DOC.read_text(encoding="utf-8")
    assert current_reference(document) == reference(), (
        "docs/validate.md disagrees with the rules: run python -m dqtool.rig.rules --docs --write docs/validate.md"
    )


def test_a_changed_rule_makes_the_reference_differ():
    changed = [
        rules.Rule(**{**vars(r), "summary": r.summary + "!"}) if r.code == "DQ004" else r for r in rules.all_rules()
    ]
    assert reference(changed) != reference()
    assert "a vertex's weights do not sum to 1!" in reference(changed)


def test_every_builtin_rule_sits_in_one_family_with_its_metadata():
    families = rules.families()
    assert {"order", "limbs", "weights", "bones", "animation", "skins"} <= set(families)
    for name, module in families.items():
        assert module.__doc__, f"family {name} has no module docstring"
        for rule in module.RULES:
            assert rules.rule_family(rule) == name
            assert rule.check.__module__ == module.__name__, f"{rule.code}'s check lives outside its family"
            for field in ("code", "name", "summary", "fix", "help", "example"):
                assert getattr(rule, field), f"{rule.code} has no {field}"
    codes = [r.code for r in rules.all_rules()]
    assert codes == sorted(codes) and len(set(codes)) == len(codes)


def test_the_registry_holds_the_builtins_and_the_example_plugins_rule():
    registered = rules.registered_rules()
    assert all(registered[r.code] is r for r in rules.all_rules())
    if "EX001" not in plugins.rules():
        pytest.skip("dqtool-example is not installed")
    assert rules.rule_family(registered["EX001"]) is None


def test_docs_cli_prints_the_reference_and_writes_it_into_a_file(tmp_path):
    printed = subprocess.run(
        [sys.executable, "-m", "dqtool.rig.rules", "--docs"], capture_output=True, text=True, check=True
    ).stdout
    assert printed == reference()
    target = tmp_path / "doc.md"
    target.write_text(f"# Title\n\n{BEGIN}\nstale\n{END}\n\nAfter.\n", encoding="utf-8")
    subprocess.run([sys.executable, "-m", "dqtool.rig.rules", "--docs", "--write", str(target)], check=True)
    assert target.read_text(encoding="utf-8") == f"# Title\n\n{reference()}\nAfter.\n"


def test_docs_write_refuses_a_file_without_the_markers(tmp_path):
    target = tmp_path / "doc.md"
    target.write_text("# no markers\n", encoding="utf-8")
    done = subprocess.run(
        [sys.executable, "-m", "dqtool.rig.rules", "--docs", "--write", str(target)], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert str(target) in done.stderr and "Traceback" not in done.stderr
    assert target.read_text(encoding="utf-8") == "# no markers\n"
    with pytest.raises(ValueError):
        replace_reference("nothing", reference())
