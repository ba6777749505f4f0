"""Hostile and broken USD input: refused in one line naming the file and the prim (and the joint, point
or time code), exit code 2, nothing written; USD -> glTF outputs pass the Khronos validator; layers that name a FIFO
or a device are refused without blocking; usd-core's diagnostics become one line.

Every broken file is made here, in ``tmp_path``, by editing the text of a small ``.usda`` that dqtool's own writer
produced from the procedural bent cylinder (one Skeleton ``/Root/cylinder`` of joints root, root/elbow,
root/elbow/tip, its SkelAnimation ``bend`` animating root/elbow at time codes 0, 15 and 30, one skinned mesh
``/Root/cylinder_1`` of 32 points with 4 influences each).
"""

from __future__ import annotations

import json
import os
import re
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from gltf_validator import errors, validate_many, validator_available

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def usda_text(tmp_path_factory) -> str:
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    folder = tmp_path_factory.mktemp("usd")
    files.save(bent_cylinder(rings=4, segments=6, frames=3), folder / "rig.usda")
    return (folder / "rig.usda").read_text()


@pytest.fixture
def make_usd(usda_text, tmp_path):
    """``make_usd(edit)``: ``tmp_path/asset/rig.usda`` holding ``edit(text)`` of the rig; ``tmp_path/out`` empty."""
    (tmp_path / "asset").mkdir()
    (tmp_path / "out").mkdir()

    def make(edit=lambda text: text) -> Path:
        path = tmp_path / "asset" / "rig.usda"
        path.write_text(edit(usda_text))
        return path

    return make


def replaced(old: str, new: str):
    """An edit replacing the first ``old`` (which must be there) with ``new``."""

    def edit(text: str) -> str:
        assert old in text, old
        return text.replace(old, new, 1)

    return edit


def all_weights(value: str):
    """An edit setting every one of the 128 jointWeights to ``value``."""
    return lambda text: re.sub(r"jointWeights = \[[^\]]*\]", "jointWeights = [" + ", ".join([value] * 128) + "]", text)


def refused_line(run_cli, usd: Path, *args: str) -> str:
    """Run ``dqtool convert USD out/copy.glb``; check the refusal contract; return the line after the file name."""
    out = usd.parent.parent / "out"
    code, _, stderr = run_cli(*args, "convert", usd, out / "copy.glb")
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"dqtool: {usd}: "), stderr
    assert not any(out.iterdir()), "nothing may be written"
    return lines[0][len(f"dqtool: {usd}: ") :]


ELBOW = '"root", "root/elbow", "root/elbow/tip"]'
GATE = {
    "joint path with a space": (
        replaced(ELBOW, '"root", "root/el bow", "root/el bow/tip"]'),
        "/Root/cylinder: joint 1 'root/el bow': not a valid joint path (at character 8 (' '): expected end of path); "
        "joints are relative prim paths such as 'root/elbow'",
    ),
    "joint path climbing": (
        replaced(ELBOW, '"root", "root/../elbow", "root/elbow/tip"]'),
        "/Root/cylinder: joint 1 'root/../elbow': not a valid joint path (at character 6 ('.'): expected prim name); "
        "joints are relative prim paths such as 'root/elbow'",
    ),
    "absolute joint path": (
        replaced(ELBOW, '"/root", "root/elbow", "root/elbow/tip"]'),
        "/Root/cylinder: joint 0 '/root': not a valid joint path (not a relative prim path); joints are relative prim "
        "paths such as 'root/elbow'",
    ),
    "duplicate joint paths": (
        replaced(ELBOW, '"root", "root/elbow", "root/elbow"]'),
        "/Root/cylinder: joints 1 and 2 are both 'root/elbow': duplicate joint paths",
    ),
    "joint index out of range": (
        replaced("jointIndices = [0, 1,", "jointIndices = [0, 7,"),
        "/Root/cylinder_1: joint index 7 at point 0 is outside 0..2",
    ),
    "elementSize mismatch": (
        lambda text: re.sub(r"(jointWeights = \[[^\]]*\]\s*\(\s*)elementSize = 4", r"\1elementSize = 2", text),
        "/Root/cylinder_1: jointIndices elementSize 4 differs from jointWeights elementSize 2",
    ),
    "weights count mismatch": (
        replaced("jointWeights = [1, 1.0821427e-10,", "jointWeights = ["),
        "/Root/cylinder_1: jointIndices has 128 entries, jointWeights 126",
    ),
    "all-zero weights": (
        all_weights("0"),
        "/Root/cylinder_1: point 0 has no joint weight: all its jointWeights are 0 (32 of 32 points have none); "
        "weight them in the DCC tool",
    ),
    "NaN point": (
        lambda text: re.sub(
            r"point3f\[\] points = \[\(1, 0, 0\), \(0.5,", "point3f[] points = [(1, 0, 0), (nan,", text
        ),
        "/Root/cylinder_1: points: point 1 is not finite (NaN or infinity)",
    ),
    "infinite normal": (
        replaced("normal3f[] normals = [(1, 0, 0)", "normal3f[] normals = [(inf, 0, 0)"),
        "/Root/cylinder_1: normals: normal 0 is not finite (NaN or infinity)",
    ),
    "huge geomBindTransform": (
        replaced("(1, 0, 0, 0), (0, 1, 0, 0)", "(1, 0, 0, 0), (3.4e38, 1, 0, 0)"),
        "/Root/cylinder_1: primvars:skel:geomBindTransform is 3.4e+38, beyond the 1e+15 dqtool computes with",
    ),
    "NaN weight": (
        replaced("jointWeights = [1,", "jointWeights = [nan,"),
        "/Root/cylinder_1: jointWeights of point 0 is not finite (NaN or infinity)",
    ),
    "NaN bind transform": (
        replaced(
            "bindTransforms = [( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1) ), ( (1, 0, 0, 0)",
            "bindTransforms = [( (1, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1) ), ( (nan, 0, 0, 0)",
        ),
        "/Root/cylinder: bindTransforms of joint 1 is not finite (NaN or infinity)",
    ),
    "infinite rest transform": (
        replaced("restTransforms = [( (1, 0, 0, 0)", "restTransforms = [( (-inf, 0, 0, 0)"),
        "/Root/cylinder: restTransforms of joint 0 is not finite (NaN or infinity)",
    ),
    "NaN animation translation": (
        replaced("0: [(0, 4, 0)]", "0: [(0, nan, 0)]"),
        "/Root/cylinder/bend: translations (time code 0, joint 0 'root/elbow'): not finite (NaN or infinity)",
    ),
    "NaN animation rotation": (
        replaced("15: [(0.9238795, 0, 0, 0.38268343)]", "15: [(nan, 0, 0, 0.38268343)]"),
        "/Root/cylinder/bend: rotations (time code 15, joint 0 'root/elbow'): not finite (NaN or infinity)",
    ),
    "infinite animation scale": (
        replaced("0: [(1, 1, 1)]", "0: [(1, inf, 1)]"),
        "/Root/cylinder/bend: scales (time code 0, joint 0 'root/elbow'): not finite (NaN or infinity)",
    ),
    "zero quaternion": (
        replaced("30: [(0.70710677, 0, 0, 0.70710677)]", "30: [(0, 0, 0, 0)]"),
        "/Root/cylinder/bend: rotations (time code 30, joint 0 'root/elbow'): a zero quaternion, which is no rotation",
    ),
    "huge transform time range": (
        replaced(
            'def SkelRoot "Root"\n{',
            'def SkelRoot "Root"\n{\n    double3 xformOp:translate.timeSamples = '
            '{ 0: (0, 0, 0), 1e12: (1, 0, 0) }\n    uniform token[] xformOpOrder = ["xformOp:translate"]',
        ),
        "/Root: transform sampled from time code 0 to 1e+12: 1000000000003 time codes to read, above the ceiling of "
        "100000 dqtool samples",
    ),
    "time codes no file can hold": (
        replaced("timeCodesPerSecond = 30", "timeCodesPerSecond = 1e-300"),
        "/Root/cylinder/bend: rotations: time code 15 at 1e-300 time codes per second is not a time dqtool can hold "
        "(not finite, or beyond 3.4e38 s)",
    ),
    "negative timeCodesPerSecond": (
        replaced("timeCodesPerSecond = 30", "timeCodesPerSecond = -30"),
        "timeCodesPerSecond -30: not a positive number",
    ),
    "animated joint twice": (
        replaced('uniform token[] joints = ["root/elbow"]', 'uniform token[] joints = ["root/elbow", "root/elbow"]'),
        "/Root/cylinder/bend: joints 1 and 0 are both 'root/elbow': each joint may be animated once",
    ),
}


@pytest.mark.parametrize("case", sorted(GATE))
def test_the_usd_gate_refuses_in_one_line(run_cli, make_usd, case):
    edit, expected = GATE[case]
    assert refused_line(run_cli, make_usd(edit)) == expected


def test_validate_refuses_invalid_joint_paths_instead_of_ok(run_cli, make_usd):
    """The issue: invalid USD joint paths gave "OK 0 errors" (UsdSkel warned and read the skeleton without them)."""
    usd = make_usd(GATE["joint path with a space"][0])
    code, stdout, stderr = run_cli("validate", "--format", "json", usd)
    assert code == 1 and stderr == ""  # what the reader refuses is validate's finding
    findings = json.loads(stdout)["findings"]
    assert [(f["code"], f["message"]) for f in findings] == [("DQ101", GATE["joint path with a space"][1])]


def test_more_time_samples_than_the_ceiling_are_refused(run_cli, make_usd, monkeypatch):
    from dqtool.io.usd import animation as usd_animation

    monkeypatch.setattr(usd_animation, "MAX_FRAMES", 2)  # the rig's rotations have 3 samples
    assert refused_line(run_cli, make_usd()) == (
        "/Root/cylinder/bend: rotations has 3 time samples, above the ceiling of 2 dqtool reads"
    )


def test_a_non_unit_quaternion_is_normalised_with_one_warning(run_cli, make_usd, tmp_path):
    usd = make_usd(replaced("15: [(0.9238795, 0, 0, 0.38268343)]", "15: [(1.847759, 0, 0, 0.76536686)]"))
    code, _, stderr = run_cli("convert", usd, tmp_path / "out" / "copy.glb")
    assert code == 0, stderr
    warnings = [line for line in stderr.splitlines() if line.startswith("dqtool: warning")]
    assert warnings == [
        "dqtool: warning: /Root/cylinder/bend: 1 joint rotations were not unit quaternions "
        "(normalised; UsdSkel would have scaled the joints)"
    ]


# ------------------------------------------------------------------------------------------------- USD -> glTF


NEGATIVE_START = replaced("0: [(1, 0, 0, 0)],", "-10: [(1, 0, 0, 0)],")


@pytest.mark.skipif(not validator_available(), reason="gltf-validator not installed (npm install)")
def test_usd_with_negative_time_codes_becomes_valid_gltf(run_cli, make_usd, tmp_path):
    """glTF key times cannot be negative: the clip is shifted to start at 0 s, with one warning line."""
    usd = make_usd(NEGATIVE_START)
    converted, baked = tmp_path / "out" / "copy.gltf", tmp_path / "out" / "baked.glb"
    shifted = (
        "dqtool: warning: animation 0 'bend' starts at -0.333333 s (a negative time code) and glTF key times "
        "cannot be negative: shifted by 0.333333 s so that its first key is at 0 s"
    )
    for args in (("convert", usd, converted), ("bake", usd, "-o", baked)):
        code, _, stderr = run_cli(*args)
        assert code == 0, stderr
        assert [line for line in stderr.splitlines() if line.startswith("dqtool:")] == [shifted]
    for report in validate_many([converted, baked]):
        assert errors(report) == []


def test_the_shift_keeps_every_key_in_its_place(make_usd, tmp_path):
    import numpy as np

    from dqtool.io import files

    source = files.load(make_usd(NEGATIVE_START))
    files.save(source, tmp_path / "out" / "copy.gltf")
    copied = files.load(tmp_path / "out" / "copy.gltf")
    before = {(c.node, c.path): c.times for c in source.animations[0].channels}
    offset = -source.animations[0].start
    assert offset == pytest.approx(10 / 30)
    for channel in copied.animations[0].channels:
        np.testing.assert_allclose(channel.times, before[(channel.node, channel.path)] + offset, atol=1e-6)
    assert source.animations[0].start < 0, "the source asset is left as it is"


# -------------------------------------------------------------------------------------- layers: FIFOs, devices


def run_dqtool(*args, timeout: float = 60, **kwargs) -> subprocess.CompletedProcess:
    """``python -m dqtool ARGS`` in a subprocess: a call that blocks fails the test by its timeout, not by hanging."""
    return subprocess.run(
        [sys.executable, "-m", "dqtool", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=REPO,
        **kwargs,
    )


def with_prim(make_usd, metadata: str) -> Path:
    """The rig with a prim ``/Extra`` whose metadata is ``metadata`` (a reference, a payload, variants)."""
    return make_usd(lambda text: text + f'\ndef Xform "Extra" (\n    {metadata}\n)\n{{\n}}\n')


LAYERS = {
    "reference to a FIFO": ("references = @pipe.usda@", "reference of /Extra 'pipe.usda': not a regular file"),
    "payload to a FIFO": ("payload = @./pipe.usda@</X>", "payload of /Extra './pipe.usda': not a regular file"),
    "reference to a device in a variant": (
        'variants = { string v = "a" }\n    prepend variantSets = "v"\n)\n{\n    variantSet "v" = {\n'
        '        "a" (references = @/dev/zero@) {\n        }\n    }\n}\ndef Xform "Unused" (',
        "reference of /Extra '/dev/zero': not a regular file",
    ),
}


@pytest.mark.parametrize("case", sorted(LAYERS))
def test_a_layer_naming_a_fifo_or_device_is_refused_without_blocking(make_usd, tmp_path, case):
    """usd-core opens references while composing: a FIFO blocked it for ever, --allow-external-paths or not."""
    metadata, expected = LAYERS[case]
    usd = with_prim(make_usd, metadata)
    os.mkfifo(tmp_path / "asset" / "pipe.usda")
    done = run_dqtool("--allow-external-paths", "convert", usd, tmp_path / "out" / "copy.glb")
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [f"dqtool: {usd}: {expected}"]
    assert not any((tmp_path / "out").iterdir())


def test_a_fifo_named_by_a_sublayer_of_a_sublayer_is_refused(make_usd, tmp_path):
    usd = make_usd(replaced("#usda 1.0\n(", "#usda 1.0\n(\n    subLayers = [@middle.usda@]"))
    (tmp_path / "asset" / "middle.usda").write_text('#usda 1.0\ndef Xform "Middle" (references = @pipe.usda@)\n{\n}\n')
    os.mkfifo(tmp_path / "asset" / "pipe.usda")
    done = run_dqtool("inspect", usd)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"dqtool: {usd}: layer 'middle.usda': reference of /Middle 'pipe.usda': not a regular file"
    ]


def test_a_value_clip_outside_the_folder_is_refused(make_usd, tmp_path):
    (tmp_path / "clip.usda").write_text('#usda 1.0\ndef Xform "Extra"\n{\n}\n')
    usd = with_prim(
        make_usd,
        "clips = { dictionary default = { asset[] assetPaths = [@../clip.usda@]\n"
        '        double2[] active = [(0, 0)]\n        string primPath = "/Extra" } }',
    )
    done = run_dqtool("inspect", usd)
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"dqtool: {usd}: clip set 'default' of /Extra '../clip.usda': resolves outside the asset's folder; pass "
        "--allow-external-paths to read it"
    ]


# ------------------------------------------------------------------------------------ usd-core diagnostics


def test_a_broken_sublayer_is_one_line_naming_it(run_cli, make_usd, tmp_path):
    usd = make_usd(replaced("#usda 1.0\n(", "#usda 1.0\n(\n    subLayers = [@broken.usda@]"))
    broken = '#usda 1.0\ndef Xform "A" {\n  double3 xformOp:translate = (1, 2\n}\n'  # the tuple is not closed
    (tmp_path / "asset" / "broken.usda").write_text(broken)
    code, _, stderr = run_cli("inspect", usd)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        f"dqtool: {usd}: cannot open as USD: {tmp_path}/asset/broken.usda:4"
    ), stderr
    assert "pxrInternal" not in stderr and ".cpp" not in stderr


def test_a_missing_reference_is_refused_not_dropped(run_cli, make_usd):
    """usd-core composes without a layer it cannot find (a warning): the stage would silently lack what it names."""
    usd = with_prim(make_usd, "references = @missing.usda@")
    code, _, stderr = run_cli("convert", usd, usd.parent.parent / "out" / "copy.usda")
    assert code == 2
    assert stderr.strip().splitlines() == [f"dqtool: {usd}: reference of /Extra 'missing.usda': no such file"]
    assert not (usd.parent.parent / "out" / "copy.usda").exists()


def test_usd_core_warnings_do_not_come_before_the_real_error(run_cli, make_usd, tmp_path):
    """A reference to a prim its layer lacks makes usd-core warn while composing; the NaN point is the error: one
    line, that one."""
    (tmp_path / "asset" / "other.usda").write_text('#usda 1.0\ndef Xform "A" {\n}\n')
    usd = with_prim(make_usd, "references = @other.usda@</Nope>")
    usd.write_text(usd.read_text().replace("point3f[] points = [(1, 0, 0)", "point3f[] points = [(nan, 0, 0)", 1))
    code, _, stderr = run_cli("convert", usd, usd.parent.parent / "out" / "copy.usda")
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"dqtool: {usd}: /Root/cylinder_1: points: point 0 is not finite (NaN or infinity)"
    ]


def file_size_limit(limit: int):
    """A ``preexec_fn`` giving the child a file size limit (a full disk, as a write sees it: EFBIG, not a signal)."""

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return limited


@pytest.mark.parametrize("output", ["big.usdc", "big.usda"])
def test_a_full_disk_writing_usd_is_one_line(make_usd, tmp_path, output):
    """The issue saw 239-2,424 lines of usd-core internals; a bake's point cache is bigger than the limit."""
    usd = make_usd()
    done = run_dqtool(
        "bake",
        usd,
        "-o",
        tmp_path / "out" / output,
        "--fps",
        "300",
        "--method",
        "lbs",
        preexec_fn=file_size_limit(50_000),
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().splitlines() == [
        f"dqtool: {tmp_path / 'out' / output}: cannot write: Error occurred writing file: File too large"
    ]
    assert not any((tmp_path / "out").iterdir()), "no partial file, no temporary folder"


def test_a_fifo_given_as_the_asset_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "pipe.usda")
    done = run_dqtool("inspect", tmp_path / "pipe.usda")
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [f"dqtool: {tmp_path / 'pipe.usda'}: not a regular file"]


def test_writing_usd_from_a_long_step_animation_is_refused_not_sampled_for_ever(run_cli, tmp_path):
    """USD interpolates linearly, so STEP keys are resampled at every time code: 3e7 of them ran without end."""
    from dqtool.io import files
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder(rings=4, segments=6, frames=3)
    for channel in asset.animations[0].channels:
        channel.times, channel.interpolation = channel.times * 1e6, "STEP"
    (tmp_path / "out").mkdir()
    files.save(asset, tmp_path / "long.gltf")
    code, _, stderr = run_cli("convert", tmp_path / "long.gltf", tmp_path / "out" / "long.usda")
    assert code == 2
    assert stderr.strip().splitlines() == [
        f"dqtool: {tmp_path / 'long.gltf'}: node 1 rotation (STEP): sampling every time code from 0 to 3e+07 makes "
        "30000001 USD samples, above the ceiling of 100000 dqtool writes"
    ]
    assert not any((tmp_path / "out").iterdir())


def test_a_time_code_rate_above_the_bake_ceiling_names_the_rate_not_fps(run_cli, make_usd):
    import re

    usd = make_usd(lambda text: re.sub(r"timeCodesPerSecond = [0-9.]+", "timeCodesPerSecond = 1000000", text))
    assert "timeCodesPerSecond = 1000000" in usd.read_text()
    code, _, stderr = run_cli("bake", usd, "-o", usd.parent.parent / "out" / "baked.usda")
    assert code == 2 and stderr.strip().splitlines() == [
        f"dqtool: {usd}: timeCodesPerSecond 1e+06 is above the 1000 frames per second a bake samples at; give --fps"
    ]
