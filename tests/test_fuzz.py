"""The fuzz targets (``fuzz/``) in a CI budget, and the detectors they rely on.

``test_fuzz_finds_nothing`` runs a fixed number of trials per target with a fixed seed (the same cases everywhere,
about 40 s on two cores) and asserts zero bad outcomes; ``python -m fuzz --minutes 30`` runs longer.
The other tests prove the harness sees what it must: a read outside the folder, a hang, a multi-line refusal.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from fuzz.execute import Trial, Workers, run_subprocess
from fuzz.outcome import GOOD, Run, outcome
from fuzz.run import fuzz, replay, table
from fuzz.targets import TARGETS

CI_SEED = 13
CI_TRIALS_PER_TARGET = 100  # 600 cases, about 40 s on two cores


@pytest.fixture
def case_root(tmp_path) -> Path:
    """A case folder: ``asset/rig.gltf`` (the procedural cylinder), ``outside/secret.bin``, an empty ``out``."""
    from fuzz.corpus import Gltf

    gltf = Gltf(tmp_path)
    gltf.save()
    return tmp_path


@pytest.mark.slow
def test_fuzz_finds_nothing():
    targets = list(TARGETS)
    tally = fuzz(targets, CI_SEED, seconds=0, out=None, jobs=2, quiet=True, trials=CI_TRIALS_PER_TARGET)
    assert tally.tried == CI_TRIALS_PER_TARGET * len(targets)
    findings = "\n".join(f"{f.target} {f.outcome}: {f.message}  ({f.command})" for f in tally.findings.values())
    assert tally.bad == 0, table(tally, targets) + "\n" + findings


def _point_buffer_out(root: Path) -> None:
    gltf = root / "asset" / "rig.gltf"
    doc = json.loads(gltf.read_text())
    shutil.copyfile(root / "asset" / doc["buffers"][0]["uri"], root / "outside" / "secret.bin")
    doc["buffers"][0]["uri"] = "../outside/secret.bin"
    gltf.write_text(json.dumps(doc))


def test_a_read_outside_the_folder_is_seen_in_a_subprocess(case_root):
    _point_buffer_out(case_root)
    argv = ["--allow-external-paths", "inspect", str(case_root / "asset" / "rig.gltf")]
    run = run_subprocess(Trial("outside", str(case_root), argv))
    assert run.code == 0, run.stderr
    assert str(case_root / "outside" / "secret.bin") in run.outside
    assert outcome(run, str(case_root)) == "read-outside"


def test_a_read_outside_the_folder_is_seen_in_process(case_root):
    _point_buffer_out(case_root)
    argv = ["--allow-external-paths", "inspect", str(case_root / "asset" / "rig.gltf")]
    with Workers(1) as workers:
        run = workers.run(0, Trial("outside", str(case_root), argv), timeout=60)
    assert run.code == 0, run.stderr
    assert str(case_root / "outside" / "secret.bin") in run.outside


def test_a_usd_layer_read_by_usd_core_is_seen(tmp_path):
    """usd-core opens layers in C++, past any Python hook: the inotify watch on ``outside/`` still sees it."""
    from dqtool.io.files import save
    from fixtures.rigs import simple_arm
    from fuzz.corpus import layout, with_layer_metadata

    asset = layout(tmp_path)
    save(simple_arm(), asset / "arm.usda")
    text = (asset / "arm.usda").read_text()
    (asset / "arm.usda").write_text(with_layer_metadata(text, "subLayers = [@../outside/secret.usda@]"))
    run = run_subprocess(Trial("usd", str(tmp_path), ["--allow-external-paths", "inspect", str(asset / "arm.usda")]))
    assert str(tmp_path / "outside" / "secret.usda") in run.outside, run.stderr


def test_clean_runs_are_ok_in_both_modes(case_root):
    argv = ["bake", str(case_root / "asset" / "rig.gltf"), "-o", str(case_root / "out" / "baked.glb")]
    sub = run_subprocess(Trial("clean", str(case_root), argv))
    assert outcome(sub, str(case_root)) == "ok", sub.stderr
    (case_root / "out" / "baked.glb").unlink()
    with Workers(1) as workers:
        inproc = workers.run(0, Trial("clean", str(case_root), argv), timeout=60)
    assert outcome(inproc, str(case_root)) == "ok", inproc.stderr
    for run in (sub, inproc):  # both capture what the CLI prints on stderr (bake's summary)
        assert run.stderr.startswith(f"{case_root / 'out' / 'baked.glb'}: 31 frames"), run.stderr


def test_a_hang_is_a_hang_and_the_worker_survives(case_root):
    argv = ["bake", str(case_root / "asset" / "rig.gltf"), "-o", str(case_root / "out" / "baked.glb")]
    with Workers(1) as workers:
        run = workers.run(0, Trial("hang", str(case_root), argv), timeout=0.001)
        assert run.timed_out and outcome(run, str(case_root)) == "hang"
        again = workers.run(0, Trial("hang", str(case_root), ["inspect", argv[1]]), timeout=60)
    assert outcome(again, str(case_root)) == "ok", again.stderr


def test_the_memory_limit_applies(case_root):
    """50 MiB of address space cannot even map numpy: the limit reaches the child, and the run is a finding."""
    argv = ["bake", str(case_root / "asset" / "rig.gltf"), "-o", str(case_root / "out" / "baked.glb")]
    run = run_subprocess(Trial("kill", str(case_root), argv), memory=50 << 20)
    assert outcome(run, str(case_root)) not in GOOD, (run.code, run.stderr[-500:])


@pytest.mark.parametrize(
    "stderr, code, expected",
    [
        ("dqtool: ROOT/asset/a.glb: accessor 3: bad\n", 2, "refused"),
        (
            "dqtool: ROOT/asset/a.glb: accessor 3: bad\ndqtool: ROOT/asset/a.glb: accessor 4: bad\n",
            2,
            "multi-line-stderr",
        ),
        ("dqtool: accessor 3: bad\n", 2, "unnamed-file"),
        ("dqtool: ROOT/asset/a.glb: cannot read: KeyError: 0\n", 2, "python-internals"),
        ("dqtool: internal error: IndexError: x (rerun with --debug)\n", 2, "internal-error"),
        ("x.py:3: RuntimeWarning: overflow\n  y = a * b\n", 0, "raw-warning"),
        ("ROOT/out/b.glb: 3 frames\ndqtool: warning: skin 0: normalised\n", 0, "ok"),
        ("", 3, "wrong-exit-code"),
        ("", -9, "kill"),
    ],
)
def test_outcomes_are_classified(stderr, code, expected):
    assert outcome(Run(code=code, stdout="", stderr=stderr, seconds=0.1), "ROOT") == expected


def test_a_measurement_file_may_list_several_problems_each_naming_it():
    stderr = "dqtool: ROOT/asset/m.yaml:3: bad\ndqtool: ROOT/asset/m.yaml:4: bad\n"
    assert outcome(Run(code=2, stdout="", stderr=stderr, seconds=0.1), "ROOT", several_lines_ok=True) == "refused"


FIXED_FINDINGS = [  # (target, seed, trial) of findings from longer runs, each fixed: they stay fixed
    ("glb", 99, 39),  # a NaN animation output: a raw numpy cast warning before the refusal
    ("usdc", 99, 51),  # an empty property name: usd-core's error while authoring the cache, an internal error
    ("gltf", 2026, 359),  # a skin joint index beyond int64: an internal OverflowError
    ("usda", 2026, 46),  # a geomBindTransform of 3.4e38: raw numpy warnings in validate
    ("usda", 2026, 55),  # a bind transform of -1e308: a float32 overflow written to glTF
    ("glb", 5, 180),  # a node scale of 1e200: finite world transforms whose products overflow in validate
    ("gltf", 5, 232),  # a NaN inverse bind: a raw numpy cast warning before another refusal
]


@pytest.mark.parametrize("target, seed, trial", FIXED_FINDINGS)
def test_a_fixed_finding_stays_fixed(target, seed, trial, capsys):
    assert replay(target, seed, trial, None) == 0, capsys.readouterr().out
