"""Compressed glTF in (EXT_meshopt_compression, KHR_draco_mesh_compression) and out (``--compress meshopt``).

Inputs: the small files in ``tests/data/compressed`` (the fixture rigs ``simple_arm`` and ``bent_cylinder`` after
``gltfpack -c``, ``gltf-transform draco`` and ``gltf-transform optimize``; see its README), and, where npm installed
them, files the real tools write from the shared assets now.  Oracles: three.js r187 (``tests/three_oracle.py``)
on the same file, the uncompressed source's pose, the Khronos validator.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from dqtool.errors import InputError
from dqtool.io import forked
from dqtool.io.gltf import read_gltf, read_json, write_gltf
from dqtool.io.gltf.document import split_glb
from fixtures.rigs import bent_cylinder, simple_arm
from tests.conftest import GLTF_ASSETS, SHARED_ASSETS
from tests.gltf_validator import errors, validate_many, validator_available
from tests.three_oracle import (
    dqtool_pose,
    matched_difference,
    model_size,
    nearest,
    rest_points,
    three_available,
    three_pose,
    tool,
)

DATA = Path(__file__).parent / "data" / "compressed"
COMMITTED = sorted(DATA.glob("*.glb"))
SOURCES = {"simple_arm": simple_arm, "cylinder": bent_cylinder}
CESIUM_MAN = SHARED_ASSETS / "gltf" / "CesiumMan" / "CesiumMan.glb"
THREE_TOLERANCE = 1e-4  # of the model size: LBS against three.js on the same file
SOURCE_TOLERANCE = 5e-3  # of the model size: dqs-bc against the uncompressed source, through quantisation
# Draco, LBS against the source: glTF-Transform's defaults store positions in 14 bits (3e-5 of the size each way)
# and normals, texture coordinates and weights in 10 to 12; the largest measured is 2.5e-4 (random_rig).
DRACO_TOLERANCE = 1e-3
ROUNDING = 2.0**-15  # --compress meshopt: relative error of a rounded float vector (docs/bake.md)
needs_three = pytest.mark.skipif(not three_available(), reason="node and npm 'three' not installed (npm install)")
needs_validator = pytest.mark.skipif(not validator_available(), reason="npm gltf-validator not installed")


def pose_time(path: Path) -> float:
    """A time 60% into the first animation (between keys, where interpolation is exercised)."""
    asset = read_gltf(path)
    return 0.6 * max(float(c.times[-1]) for c in asset.animations[0].channels)


@pytest.fixture(scope="module")
def sources(tmp_path_factory) -> dict[str, Path]:
    """The uncompressed fixture rigs the committed files were made from, written as GLB."""
    folder = tmp_path_factory.mktemp("sources")
    written = {}
    for name, build in SOURCES.items():
        written[name] = folder / f"{name}.glb"
        write_gltf(build(), written[name])
    return written


def source_of(path: Path, sources: dict[str, Path]) -> Path:
    return sources[path.name.split(".")[0]]


# ------------------------------------------------------------------------------------------- reading: committed


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: p.name)
def test_committed_file_uses_its_compression(path):
    required = read_json(path).get("extensionsRequired", [])
    expected = "KHR_draco_mesh_compression" if ".draco." in path.name else "EXT_meshopt_compression"
    assert expected in required


@pytest.mark.parametrize(
    "path", [p for p in COMMITTED if ".optimize." not in p.name or "cylinder" in p.name], ids=lambda p: p.name
)
def test_compressed_file_poses_as_its_source(path, sources):
    """LBS and dqs-bc of the compressed file equal the source's (vertices matched at rest) within quantisation.

    simple_arm.optimize is left out: glTF-Transform's QUATERNION filter turns its zero CUBICSPLINE tangents into
    (1, 0, 0, 0), a different animation (which three.js plays as dqtool does: see the test below)."""
    source = source_of(path, sources)
    when = pose_time(source)
    rest, source_rest = rest_points(path), rest_points(source)
    size = model_size(source_rest)
    for method in ("lbs", "dqs-bc"):
        difference = matched_difference(
            rest, dqtool_pose(path, method, when), source_rest, dqtool_pose(source, method, when)
        )
        tolerance = DRACO_TOLERANCE if method == "lbs" and ".draco." in path.name else SOURCE_TOLERANCE
        assert difference < tolerance * size, (method, difference / size)


@needs_three
@pytest.mark.parametrize("path", [p for p in COMMITTED if ".draco." not in p.name], ids=lambda p: p.name)
def test_lbs_equals_three_js_on_the_same_file(path):
    when = pose_time(path)
    ours = dqtool_pose(path, "lbs", when)
    theirs = three_pose(path, 0, when)
    assert theirs.shape == ours.shape
    assert np.abs(ours - theirs).max() < THREE_TOLERANCE * model_size(ours)


def test_draco_decodes_every_attribute_the_skin_needs(sources):
    compressed = read_gltf(DATA / "cylinder.draco.glb").meshes[0].primitives[0]
    plain = read_gltf(sources["cylinder"]).meshes[0].primitives[0]
    assert compressed.vertex_count == plain.vertex_count
    assert compressed.normals is not None and compressed.weights is not None and compressed.joints is not None
    match = nearest(compressed.positions.astype(np.float64), plain.positions.astype(np.float64))
    step = np.ptp(plain.positions, axis=0).max() / 2**13  # gltf-transform's default 14-bit positions, rounded
    assert np.abs(compressed.positions - plain.positions[match]).max() < step
    assert len(np.unique(match)) == plain.vertex_count  # one decoded vertex for each source vertex
    np.testing.assert_allclose(compressed.weights, plain.weights[match], atol=2**-10)
    np.testing.assert_array_equal(
        compressed.joints[compressed.weights > 0.01], plain.joints[match][compressed.weights > 0.01]
    )


@pytest.mark.parametrize("name", ["cylinder.packc.glb", "simple_arm.draco.glb"])
def test_every_command_reads_compressed_files(run_cli, tmp_path, name):
    path = DATA / name
    assert run_cli("inspect", path)[0] == 0
    assert run_cli("validate", path)[0] in (0, 1)  # 1: a finding about the rig, not a refusal
    assert run_cli("pose", path, "--time", "0.5", "-o", tmp_path / "p.npy")[0] == 0
    assert run_cli("bake", path, "-o", tmp_path / "b.glb")[0] == 0
    code, _, err = run_cli("convert", path, tmp_path / "c.usda")
    assert code == 0, err


@needs_validator
def test_rewritten_file_is_plain_and_valid(tmp_path):
    written = tmp_path / "plain.glb"
    write_gltf(read_gltf(DATA / "cylinder.packc.glb"), written)
    doc = read_json(written)
    assert not {"EXT_meshopt_compression", "KHR_draco_mesh_compression"} & set(doc.get("extensionsUsed", []))
    assert len(doc["buffers"]) == 1
    assert errors(validate_many([written])[0]) == []


# ------------------------------------------------------------------------------------------- reading: hostile


def glb_parts(path: Path) -> tuple[dict, bytearray]:
    json_bytes, binary = split_glb(path.read_bytes(), path)
    return json.loads(json_bytes), bytearray(binary or b"")


def write_glb(path: Path, doc: dict, binary: bytes) -> Path:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    binary = bytes(binary) + b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<I4s", len(text), b"JSON") + text + struct.pack("<I4s", len(binary), b"BIN\0") + binary
    path.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks)
    return path


def meshopt_view(doc: dict, mode: str = "ATTRIBUTES") -> tuple[int, dict]:
    return next(
        (i, v["extensions"]["EXT_meshopt_compression"])
        for i, v in enumerate(doc["bufferViews"])
        if v.get("extensions", {}).get("EXT_meshopt_compression", {}).get("mode") == mode
    )


@pytest.mark.parametrize("mode", ["ATTRIBUTES", "TRIANGLES"])
def test_corrupt_meshopt_data_is_one_line_naming_the_view(run_cli, tmp_path, mode):
    doc, binary = glb_parts(DATA / "cylinder.packc.glb")
    index, ext = meshopt_view(doc, mode)
    start = ext.get("byteOffset", 0)
    binary[start : start + ext["byteLength"]] = b"\xff" * ext["byteLength"]
    path = write_glb(tmp_path / "corrupt.glb", doc, binary)
    code, out, err = run_cli("inspect", path)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and f"bufferView {index}: the meshopt-compressed data cannot be decoded" in err


@pytest.mark.parametrize(
    "change, message",
    [
        ({"mode": "STRIPS"}, "unknown mode 'STRIPS'"),
        ({"byteStride": 6}, "byteStride 6; ATTRIBUTES need a multiple of 4"),
        ({"filter": "WAVELET"}, "unknown filter 'WAVELET'"),
        ({"buffer": 7}, "names missing buffer 7"),
        ({"count": -1}, "invalid count -1"),
        ({"byteLength": 10**9}, "spans bytes"),
        ({"count": 2**40}, "memory"),
    ],
)
def test_malformed_meshopt_extension_is_refused(tmp_path, change, message):
    doc, binary = glb_parts(DATA / "cylinder.packc.glb")
    meshopt_view(doc)[1].update(change)
    with pytest.raises(InputError, match=message):
        read_gltf(write_glb(tmp_path / "bad.glb", doc, binary))


def test_truncated_draco_data_is_one_line(run_cli, tmp_path):
    doc, binary = glb_parts(DATA / "simple_arm.draco.glb")
    view = doc["bufferViews"][
        doc["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]["bufferView"]
    ]
    start = view.get("byteOffset", 0)
    binary[start + view["byteLength"] // 3 : start + view["byteLength"]] = bytes(
        view["byteLength"] - view["byteLength"] // 3
    )
    code, _, err = run_cli(
        "pose", write_glb(tmp_path / "cut.glb", doc, binary), "--time", "0", "-o", tmp_path / "p.npy"
    )
    assert code == 2 and err.count("\n") == 1
    assert "mesh 0 primitive 0: the Draco data cannot be decoded" in err
    assert not (tmp_path / "p.npy").exists()


def test_the_primitive_whose_draco_data_is_bad_is_named(tmp_path):
    """Two Draco primitives decode in one child; the refusal names the second, whose bytes are cut."""
    doc, binary = glb_parts(DATA / "simple_arm.draco.glb")
    first = doc["meshes"][0]["primitives"][0]
    second = json.loads(json.dumps(first))
    for name, index in [*first["attributes"].items(), ("indices", first["indices"])]:
        doc["accessors"].append(dict(doc["accessors"][index]))
        (second["attributes"] if name != "indices" else second)[name] = len(doc["accessors"]) - 1
    view = doc["bufferViews"][first["extensions"]["KHR_draco_mesh_compression"]["bufferView"]]
    start = view.get("byteOffset", 0)
    cut = binary[start : start + view["byteLength"] // 2]
    binary += b"\0" * (-len(binary) % 4)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(cut)})
    binary += cut
    doc["buffers"][0]["byteLength"] = len(binary) + (-len(binary) % 4)
    second["extensions"]["KHR_draco_mesh_compression"]["bufferView"] = len(doc["bufferViews"]) - 1
    doc["meshes"][0]["primitives"].append(second)
    with pytest.raises(InputError, match="mesh 0 primitive 1: the Draco data cannot be decoded"):
        read_gltf(write_glb(tmp_path / "two.glb", doc, binary))
    second["extensions"]["KHR_draco_mesh_compression"]["bufferView"] = first["extensions"][
        "KHR_draco_mesh_compression"
    ]["bufferView"]
    both = read_gltf(write_glb(tmp_path / "two_good.glb", doc, binary)).meshes[0].primitives
    np.testing.assert_array_equal(both[0].positions, both[1].positions)


def test_draco_count_that_does_not_match_the_accessor(tmp_path):
    doc, binary = glb_parts(DATA / "simple_arm.draco.glb")
    doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["count"] += 1
    with pytest.raises(InputError, match="Draco decodes POSITION as 52 elements of 3 components, the accessor says 53"):
        read_gltf(write_glb(tmp_path / "count.glb", doc, binary))


def test_draco_without_dracopy_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "DracoPy", None)
    with pytest.raises(InputError, match=r"reading it needs DracoPy \(pip install 'dqtool\[compression\]'\)"):
        read_gltf(DATA / "simple_arm.draco.glb")


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork: the decoder runs in-process")
def test_a_crashing_decoder_is_a_refusal_not_a_crash():
    def crash():
        os.kill(os.getpid(), signal.SIGSEGV)

    with pytest.raises(forked.ChildFailed, match="the decoder crashed"):
        forked.run_in_child(crash, "decoding")
    with pytest.raises(forked.ChildFailed, match="did not finish in 0.5 s"):
        forked.run_in_child(lambda: time.sleep(30), "decoding", timeout=0.5)
    with pytest.raises(forked.ChildFailed, match="no such data"):
        forked.run_in_child(lambda: (_ for _ in ()).throw(ValueError("no such data")), "decoding")
    assert forked.run_in_child(lambda: np.arange(3), "decoding").tolist() == [0, 1, 2]


# ----------------------------------------------------------------------------------------- reading: real tools


TOOL_RUNS = {
    "gltf-transform quantize": ("gltf-transform", ["quantize", "{src}", "{out}"]),
    "gltf-transform meshopt": ("gltf-transform", ["meshopt", "{src}", "{out}"]),
    "gltf-transform draco": ("gltf-transform", ["draco", "{src}", "{out}"]),
    "gltf-transform optimize": ("gltf-transform", ["optimize", "{src}", "{out}"]),
    "gltfpack": ("gltfpack", ["-i", "{src}", "-o", "{out}"]),
    "gltfpack -c": ("gltfpack", ["-c", "-i", "{src}", "-o", "{out}"]),
}


def one_pixel_png() -> bytes:
    """A valid 1x1 RGBA PNG."""

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", 1, 1, 8, 6, 0, 0, 0)
    pixels = zlib.compress(b"\0\xff\xff\xff\xff")
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", pixels) + chunk(b"IEND", b"")


def tool_input(source: Path, folder: Path) -> Path:
    """``source`` copied into ``folder`` with its folder's files, and a 1-pixel PNG for every image it names that
    is missing (the Kenney character refers to a texture that is not shipped; glTF-Transform refuses to load it)."""
    shutil.copytree(source.parent, folder, dirs_exist_ok=True)
    for image in read_json(source).get("images", []):
        uri = image.get("uri")
        if isinstance(uri, str) and not uri.startswith("data:") and not (folder / uri).exists():
            (folder / uri).parent.mkdir(parents=True, exist_ok=True)
            (folder / uri).write_bytes(one_pixel_png())
    return folder / source.name


@pytest.mark.slow
@pytest.mark.parametrize("run", TOOL_RUNS, ids=lambda r: r.replace(" ", "_"))
@pytest.mark.parametrize("asset", [*GLTF_ASSETS, "cylinder"], ids=lambda a: a if isinstance(a, str) else a.stem)
def test_files_the_real_tools_write(tmp_path, sources, run, asset):
    """Every shared asset and the cylinder fixture through each tool: LBS as three.js gives it on the same file
    (Draco: three.js's Draco loader needs a browser worker, so the source comparison below stands for it), dqs-bc
    as the uncompressed source gives it."""
    program, arguments = TOOL_RUNS[run]
    executable = tool(program)
    if executable is None:
        pytest.skip(f"npm {program} not installed (npm install)")
    source = sources["cylinder"] if asset == "cylinder" else tool_input(asset, tmp_path / "source")
    out = tmp_path / "compressed.glb"
    command = [str(executable), *(a.format(src=source, out=out) for a in arguments)]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    when = pose_time(source)
    rest, source_rest = rest_points(out), rest_points(source)
    size = model_size(source_rest)
    lbs = dqtool_pose(out, "lbs", when)
    if "draco" in run:
        lbs_source = matched_difference(rest, lbs, source_rest, dqtool_pose(source, "lbs", when))
        assert lbs_source < DRACO_TOLERANCE * size
    elif three_available():
        assert np.abs(lbs - three_pose(out, 0, when)).max() < THREE_TOLERANCE * size
    dqs = matched_difference(rest, dqtool_pose(out, "dqs-bc", when), source_rest, dqtool_pose(source, "dqs-bc", when))
    assert dqs < SOURCE_TOLERANCE * size


# ---------------------------------------------------------------------------------------------------- writing


def test_compress_meshopt_rounds_within_the_stated_bound(tmp_path):
    asset = bent_cylinder()
    plain, rounded, lossless = tmp_path / "plain.glb", tmp_path / "meshopt.glb", tmp_path / "lossless.glb"
    write_gltf(asset, plain)
    write_gltf(asset, rounded, compress="meshopt")
    write_gltf(asset, lossless, compress="meshopt-lossless")
    assert "EXT_meshopt_compression" in read_json(rounded)["extensionsRequired"]
    assert rounded.stat().st_size < lossless.stat().st_size < plain.stat().st_size
    exact, back, same = (read_gltf(p).meshes[0].primitives[0] for p in (plain, rounded, lossless))
    bound = ROUNDING * np.abs(exact.positions).max(axis=1, keepdims=True) * 2  # the shared power of two above it
    assert (np.abs(back.positions - exact.positions) <= bound).all()
    assert np.abs(back.positions - exact.positions).max() > 0  # rounded, not stored as is
    np.testing.assert_array_equal(back.weights, exact.weights)
    np.testing.assert_array_equal(same.positions, exact.positions)
    np.testing.assert_array_equal(np.sort(same.triangles(), axis=1), np.sort(exact.triangles(), axis=1))
    accessor = read_json(rounded)["accessors"][
        read_json(rounded)["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    ]
    np.testing.assert_array_equal(accessor["min"], back.positions.min(axis=0))
    np.testing.assert_array_equal(accessor["max"], back.positions.max(axis=0))


@needs_validator
@needs_three
@pytest.mark.parametrize("mode", ["full", "corrective"])
def test_bake_compress_meshopt_plays_as_the_uncompressed_bake(run_cli, tmp_path, mode):
    source = CESIUM_MAN if CESIUM_MAN.exists() else pytest.skip("shared asset CesiumMan not present")
    plain, packed = tmp_path / "plain.glb", tmp_path / "meshopt.glb"
    assert run_cli("bake", source, "--mode", mode, "-o", plain)[0] == 0
    assert run_cli("bake", source, "--mode", mode, "--compress", "meshopt", "-o", packed)[0] == 0
    assert [errors(r) for r in validate_many([plain, packed])] == [[], []]
    assert packed.stat().st_size < 0.7 * plain.stat().st_size
    for when in (0.3, 1.1):
        expected = three_pose(plain, 0, when, every_mesh=True)
        played = three_pose(packed, 0, when, every_mesh=True)
        assert np.abs(played - expected).max() < 4 * ROUNDING * np.abs(expected).max()


@pytest.mark.parametrize("output", ["out.usda", "out.npy"])
def test_compress_is_for_gltf_output(run_cli, tmp_path, output):
    code, _, err = run_cli(
        "pose", DATA / "simple_arm.packc.glb", "--time", "0", "--compress", "meshopt", "-o", tmp_path / output
    )
    assert code == 2 and "--compress meshopt applies to .glb and .gltf output" in err
    code, _, err = run_cli("bake", DATA / "simple_arm.packc.glb", "--compress", "meshopt", "-o", tmp_path / "b.usda")
    assert code == 2 and "--compress meshopt applies to .glb and .gltf output" in err


WRITING_COMMANDS = {
    "convert": ["convert", "{src}", "{out}"],
    "pose": ["pose", "{src}", "--time", "0.5", "-o", "{out}"],
    "reorder": ["reorder", "{src}", "-o", "{out}"],
    "align": ["align", "{src}", "--axis", "+y", "-o", "{out}"],
    "radii": ["radii", "{src}", "-o", "{out}"],
    "uv": ["uv", "{src}", "--force", "-o", "{out}"],
    "template": ["template", "arm", "-o", "{out}"],
}


@pytest.mark.parametrize("command", WRITING_COMMANDS)
def test_every_command_that_writes_gltf_takes_compress(run_cli, tmp_path, command):
    out = tmp_path / "out.glb"
    argv = [a.format(src=DATA / "simple_arm.packc.glb", out=out) for a in WRITING_COMMANDS[command]]
    code, _, err = run_cli(*argv, "--compress", "meshopt")
    assert code == 0, err
    assert read_json(out)["extensionsRequired"] == ["EXT_meshopt_compression"]
    assert read_gltf(out).meshes
