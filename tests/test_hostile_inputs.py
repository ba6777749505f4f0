"""Hostile and broken inputs: each is refused in one line naming the file and the object, exit code 2,
no traceback, nothing written, and nothing read from outside the asset's folder.

Every hostile file is made here, in ``tmp_path``, by editing a small glTF that dqtool's own writer produced from
the procedural bent cylinder.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

SECRET = b"SECRET-BYTES-OUTSIDE-THE-FOLDER:" * 128  # longer than the rig's buffer, so it would be readable


@pytest.fixture(scope="module")
def made_rig(tmp_path_factory) -> Path:
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    folder = tmp_path_factory.mktemp("rig")
    write_gltf(bent_cylinder(rings=4, segments=6, frames=3), folder / "rig.gltf")
    return folder


@pytest.fixture
def rig(made_rig, tmp_path) -> Path:
    """``tmp_path/asset/rig.gltf`` (with its ``rig.bin``), an ``outside/secret.bin`` beside the folder, an empty
    ``out`` folder for outputs."""
    shutil.copytree(made_rig, tmp_path / "asset")
    (tmp_path / "outside").mkdir()
    (tmp_path / "outside" / "secret.bin").write_bytes(SECRET)
    (tmp_path / "out").mkdir()
    return tmp_path / "asset" / "rig.gltf"


def edit(gltf: Path, change) -> Path:
    doc = json.loads(gltf.read_text())
    change(doc)
    gltf.write_text(json.dumps(doc))
    return gltf


def buffer_uri(gltf: Path, uri: str) -> Path:
    return edit(gltf, lambda doc: doc["buffers"][0].update(uri=uri))


def refused(run_cli, gltf: Path, *args: str, command: str = "convert") -> str:
    """Run ``command`` on ``gltf`` (convert: into ``out/``); check the contract of a refusal; return the line."""
    out = gltf.parent.parent / "out"
    extra = [str(out / "copy.glb")] if command == "convert" else []
    code, stdout, stderr = run_cli(*args, command, str(gltf), *extra)
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert str(gltf) in lines[0] and "Traceback" not in stderr
    assert not any(out.iterdir()), "nothing may be written"
    assert SECRET[:32].decode() not in stdout + stderr
    return lines[0]


OUTSIDE = {
    "climbing": lambda tmp: "../outside/secret.bin",
    "absolute": lambda tmp: str(tmp / "outside" / "secret.bin"),
    "percent-encoded": lambda tmp: "%2e%2e/outside/secret.bin",
    "percent-encoded slash": lambda tmp: "..%2Foutside%2Fsecret.bin",
}


@pytest.mark.parametrize("spelling", sorted(OUTSIDE))
def test_a_buffer_outside_the_folder_is_refused(run_cli, rig, tmp_path, spelling):
    uri = OUTSIDE[spelling](tmp_path)
    line = refused(run_cli, buffer_uri(rig, uri))
    assert line == (
        f"dqtool: {rig}: buffer 0 uri {uri!r}: resolves outside the asset's folder; "
        "pass --allow-external-paths to read it"
    )


def test_a_symlink_pointing_out_is_refused(run_cli, rig, tmp_path):
    (rig.parent / "link.bin").symlink_to(tmp_path / "outside" / "secret.bin")
    line = refused(run_cli, buffer_uri(rig, "link.bin"))
    assert "buffer 0 uri 'link.bin': resolves outside the asset's folder" in line


def test_a_symlink_inside_the_folder_is_followed(run_cli, rig):
    (rig.parent / "link.bin").symlink_to(rig.parent / "rig.bin")
    code, _, stderr = run_cli("inspect", buffer_uri(rig, "link.bin"))
    assert code == 0, stderr


def test_allow_external_paths_reads_outside(run_cli, rig, tmp_path):
    (tmp_path / "outside" / "rig.bin").write_bytes((rig.parent / "rig.bin").read_bytes())
    gltf = buffer_uri(rig, "../outside/rig.bin")
    code, _, stderr = run_cli("--allow-external-paths", "convert", gltf, tmp_path / "out" / "copy.glb")
    assert code == 0, stderr


@pytest.mark.parametrize("uri", ["https://example.com/rig.bin", "http://127.0.0.1:9/rig.bin", "file:///etc/passwd"])
def test_a_buffer_with_a_scheme_is_never_fetched(run_cli, rig, uri):
    line = refused(run_cli, buffer_uri(rig, uri), "--allow-external-paths")
    scheme = uri.split(":")[0]
    assert line.endswith(
        f"buffer 0 uri {uri!r}: {scheme}: URIs are never fetched; put the file next to the asset "
        "and name it by a relative path"
    )


def test_a_fifo_is_refused_without_blocking(run_cli, rig):
    os.mkfifo(rig.parent / "pipe.bin")
    line = refused(run_cli, buffer_uri(rig, "pipe.bin"), "--allow-external-paths")
    assert line.endswith("buffer 0 uri 'pipe.bin': not a regular file (a FIFO)")


def test_a_folder_is_refused(run_cli, rig):
    (rig.parent / "sub").mkdir()
    line = refused(run_cli, buffer_uri(rig, "sub"))
    assert line.endswith("buffer 0 uri 'sub': not a regular file (a folder)")


def test_dev_zero_is_refused_even_when_external_paths_are_allowed(run_cli, rig):
    line = refused(run_cli, buffer_uri(rig, "/dev/zero"), "--allow-external-paths")
    assert line.endswith("buffer 0 uri '/dev/zero': not a regular file (a character device)")


def test_dev_zero_is_outside_the_folder(run_cli, rig):
    assert "resolves outside the asset's folder" in refused(run_cli, buffer_uri(rig, "/dev/zero"))


def test_a_short_buffer_file_is_refused(run_cli, rig):
    (rig.parent / "short.bin").write_bytes(b"\0" * 10)
    length = json.loads(rig.read_text())["buffers"][0]["byteLength"]
    line = refused(run_cli, buffer_uri(rig, "short.bin"))
    assert line.endswith(f"buffer 0 uri 'short.bin': truncated: the file holds 10 bytes, byteLength says {length}")


def test_a_huge_buffer_file_is_read_only_up_to_byte_length(run_cli, rig):
    data = (rig.parent / "rig.bin").read_bytes()
    with open(rig.parent / "huge.bin", "wb") as handle:
        handle.write(data)
        handle.truncate(64 << 30)  # sparse: 64 GiB on paper, nothing on disk
    code, _, stderr = run_cli("inspect", buffer_uri(rig, "huge.bin"))
    assert code == 0, stderr


def test_an_image_uri_outside_the_folder_is_refused(run_cli, rig):
    gltf = edit(rig, lambda doc: doc.update(images=[{"uri": "../outside/secret.bin"}]))
    line = refused(run_cli, gltf)
    assert line.endswith(
        "image 0 uri '../outside/secret.bin': resolves outside the asset's folder; "
        "pass --allow-external-paths to read it"
    )


def test_an_image_uri_with_a_scheme_is_refused(run_cli, rig):
    gltf = edit(rig, lambda doc: doc.update(images=[{"uri": "https://example.com/t.png"}]))
    assert "image 0 uri 'https://example.com/t.png': https: URIs are never fetched" in refused(run_cli, gltf)


def test_debug_keeps_exit_code_2_with_the_traceback(run_cli, rig):
    code, _, stderr = run_cli("--debug", "inspect", buffer_uri(rig, "../outside/secret.bin"))
    assert code == 2 and "Traceback" in stderr and "resolves outside the asset's folder" in stderr


# ------------------------------------------------------------------------------------ allocation gates (item 1)


def position_accessor(doc) -> int:
    return doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]


def edit_position(gltf: Path, **changes) -> tuple[Path, int]:
    index = position_accessor(json.loads(gltf.read_text()))
    return edit(gltf, lambda doc: doc["accessors"][index].update(changes)), index


def test_an_unbacked_accessor_above_the_ceiling_is_refused(run_cli, rig):
    gltf, index = edit_position(rig, count=1 << 25)
    edit(gltf, lambda doc: doc["accessors"][index].pop("bufferView"))
    line = refused(run_cli, gltf, "--max-memory", "256MiB", command="inspect")
    assert f"accessor {index}: decoding {1 << 25} VEC3 elements" in line
    assert line.endswith(
        "needs about 1.5 GiB of memory, above the ceiling of 256 MiB (raise it with dqtool --max-memory SIZE)"
    )


def test_a_count_beyond_the_bytes_is_refused(run_cli, rig):
    gltf, index = edit_position(rig, count=1 << 40)
    assert f"accessor {index}: needs bytes 0.." in refused(run_cli, gltf, command="inspect")


@pytest.mark.parametrize("value", [-4, 1.5, "8"])
def test_an_invalid_accessor_byte_offset_is_refused(run_cli, rig, value):
    gltf, index = edit_position(rig, byteOffset=value)
    line = refused(run_cli, gltf, command="inspect")
    assert line.endswith(f"accessor {index}: invalid byteOffset {value!r} (must be an integer >= 0)")


def test_a_negative_buffer_view_offset_is_refused(run_cli, rig):
    doc = json.loads(rig.read_text())
    index = position_accessor(doc)
    view = doc["accessors"][index]["bufferView"]
    gltf = edit(rig, lambda doc: doc["bufferViews"][view].update(byteOffset=-12))
    line = refused(run_cli, gltf, command="inspect")
    assert line.endswith(f"accessor {index}: bufferView {view}: invalid byteOffset -12 (must be an integer >= 0)")


@pytest.mark.parametrize("stride", [-12, 0, 256, 1 << 40])
def test_an_invalid_byte_stride_is_refused(run_cli, rig, stride):
    doc = json.loads(rig.read_text())
    index = position_accessor(doc)
    view = doc["accessors"][index]["bufferView"]
    gltf = edit(rig, lambda doc: doc["bufferViews"][view].update(byteStride=stride))
    line = refused(run_cli, gltf, command="inspect")
    assert line.endswith(f"accessor {index}: bufferView {view} has an invalid byteStride {stride} (must be 4..252)")


def test_a_skin_with_more_joints_than_nodes_is_refused(run_cli, rig):
    gltf = edit(rig, lambda doc: doc["skins"][0].update(joints=[0] * 200_000))
    line = refused(run_cli, gltf, command="inspect")
    nodes = len(json.loads(gltf.read_text())["nodes"])
    said = f"skin 0: 200000 joints, more than the file's {nodes} nodes or the 65536 a skin can index"
    assert line.endswith(said)
    code, out, stderr = run_cli("validate", "--format", "json", gltf)
    assert (code, stderr) == (1, "") and [f["message"] for f in json.loads(out)["findings"]] == [said]


def test_a_skin_above_65536_joints_is_refused(run_cli, rig):
    def many_nodes(doc):
        doc["nodes"] += [{} for _ in range(70_000)]
        doc["skins"][0]["joints"] = list(range(len(doc["nodes"])))[-66_000:]

    line = refused(run_cli, edit(rig, many_nodes), command="inspect")
    assert "skin 0: 66000 joints, more than the file's 70004 nodes or the 65536 a skin can index" in line


def test_duplicate_skin_joints_are_refused(run_cli, rig):
    gltf = edit(rig, lambda doc: doc["skins"][0]["joints"].__setitem__(1, doc["skins"][0]["joints"][0]))
    joint = json.loads(gltf.read_text())["skins"][0]["joints"][0]
    assert refused(run_cli, gltf, command="inspect").endswith(f"skin 0: joint node {joint} is listed more than once")


def test_a_node_cycle_is_refused(run_cli, rig):
    def child_of_its_child(doc):
        doc["nodes"][doc["nodes"][0]["children"][0]].setdefault("children", []).append(0)

    gltf = edit(rig, child_of_its_child)
    name = json.loads(gltf.read_text())["nodes"][0].get("name", "")
    assert refused(run_cli, gltf, command="inspect").endswith(
        f"node 0 {name!r}: the node hierarchy has a cycle through it"
    )


def test_a_long_node_cycle_is_refused_quickly(run_cli, rig):
    import time

    def cycle(doc):
        first = len(doc["nodes"])
        doc["nodes"] += [{"children": [first + (k + 1) % 100_000]} for k in range(100_000)]

    gltf = edit(rig, cycle)
    started = time.perf_counter()
    assert "the node hierarchy has a cycle through it" in refused(run_cli, gltf, command="inspect")
    assert time.perf_counter() - started < 5


# ----------------------------------------------------------------------------------------- bounded work (item 3)


@pytest.mark.parametrize("fps", ["1e6", "0", "-30", "inf"])
def test_bake_refuses_an_fps_out_of_range_before_any_work(run_cli, rig, fps):
    out = rig.parent.parent / "out"
    code, stdout, stderr = run_cli("bake", rig, "--fps", fps, "-o", out / "baked.glb")
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr
    assert "Invalid value for '--fps'" in stderr and "0<x<=1000" in stderr
    assert not any(out.iterdir())


def test_bake_refuses_too_many_frames_before_any_work(run_cli, tmp_path):
    from dqtool.bake.sampling import MAX_FRAMES
    from dqtool.io.gltf import write_gltf
    from fixtures.rigs import bent_cylinder

    asset = bent_cylinder(rings=4, segments=6, frames=3)
    for channel in asset.animations[0].channels:
        channel.times = channel.times * 10_000  # three keys over 10,000 s: 300,002 frames at 30 fps
    gltf = tmp_path / "asset" / "long.gltf"
    gltf.parent.mkdir()
    write_gltf(asset, gltf)
    (tmp_path / "out").mkdir()
    code, _, stderr = run_cli("bake", gltf, "-o", tmp_path / "out" / "baked.glb")
    assert code == 2 and stderr.strip().splitlines() == [
        f"dqtool: {gltf}: animation 0 'bend': 0 s to 10000 s at 30 fps makes 300002 frames, above the ceiling of "
        f"{MAX_FRAMES} a bake samples"
    ]
    assert not any((tmp_path / "out").iterdir())


# ---------------------------------------------------------------------------------------------- USD layers (item 2)


@pytest.fixture(scope="module")
def made_usd(made_rig, tmp_path_factory) -> Path:
    from dqtool.io import files

    folder = tmp_path_factory.mktemp("usd")
    files.save(files.load(made_rig / "rig.gltf"), folder / "rig.usda")
    return folder / "rig.usda"


def usd_with(made_usd, tmp_path, add) -> Path:
    """``tmp_path/asset/rig.usda`` with ``add(root layer)`` applied, ``outside/secret.usda`` beside the folder."""
    from pxr import Sdf

    (tmp_path / "asset").mkdir()
    (tmp_path / "outside").mkdir()
    (tmp_path / "out").mkdir()
    (tmp_path / "outside" / "secret.usda").write_text('#usda 1.0\n\ndef Xform "SecretPrim"\n{\n}\n')
    layer = Sdf.Layer.FindOrOpen(str(made_usd))
    copy = tmp_path / "asset" / "rig.usda"
    layer.Export(str(copy))
    changed = Sdf.Layer.FindOrOpen(str(copy))
    add(changed)
    changed.Save()
    return copy


def test_a_usd_sublayer_outside_the_folder_is_refused(run_cli, made_usd, tmp_path):
    usd = usd_with(made_usd, tmp_path, lambda layer: layer.subLayerPaths.append("../outside/secret.usda"))
    code, stdout, stderr = run_cli("convert", usd, tmp_path / "out" / "copy.glb")
    assert code == 2 and stderr.strip().splitlines() == [
        f"dqtool: {usd}: subLayer '../outside/secret.usda': resolves outside the asset's folder; "
        "pass --allow-external-paths to read it"
    ]
    assert not any((tmp_path / "out").iterdir()) and "SecretPrim" not in stdout + stderr


def test_a_usd_reference_outside_the_folder_is_refused(run_cli, made_usd, tmp_path):
    from pxr import Sdf

    def reference(layer):
        prim = Sdf.CreatePrimInLayer(layer, "/Extra")
        prim.specifier = Sdf.SpecifierDef
        prim.referenceList.Prepend(Sdf.Reference(str(tmp_path / "outside" / "secret.usda"), "/SecretPrim"))

    usd = usd_with(made_usd, tmp_path, reference)
    code, _, stderr = run_cli("inspect", usd)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and "resolves outside the asset's folder" in stderr
    code, _, stderr = run_cli("--allow-external-paths", "inspect", usd)
    assert code == 0, stderr


def test_a_usd_fifo_sublayer_is_refused_without_blocking(run_cli, made_usd, tmp_path):
    usd = usd_with(made_usd, tmp_path, lambda layer: layer.subLayerPaths.append("pipe.usda"))
    os.mkfifo(tmp_path / "asset" / "pipe.usda")
    code, _, stderr = run_cli("inspect", usd)
    assert code == 2 and stderr.strip().splitlines() == [f"dqtool: {usd}: subLayer 'pipe.usda': not a regular file"]


def test_allow_external_paths_reaches_the_workers_of_a_batch(run_cli, rig, tmp_path):
    (tmp_path / "outside" / "rig.bin").write_bytes((rig.parent / "rig.bin").read_bytes())
    second = rig.with_name("second.gltf")
    shutil.copy(buffer_uri(rig, "../outside/rig.bin"), second)
    code, out, stderr = run_cli("validate", rig, second, "--jobs", "2", "--format", "json")
    assert code == 1 and "resolves outside the asset's folder" in out  # validate's DQ102 finding
    code, out, stderr = run_cli("--allow-external-paths", "validate", rig, second, "--jobs", "2")
    assert code in (0, 1) and "resolves outside" not in out + stderr


def test_a_reader_warning_is_dropped_when_the_command_then_refuses(run_cli, rig, tmp_path):
    """A repaired rotation is said after a command that succeeds; before a refusal it would make two lines."""

    def unnormalised(doc):
        doc["nodes"][1]["rotation"] = [0.0, 0.0, 0.0, 2.0]

    bad = edit(rig, unnormalised)
    code, _, err = run_cli("pose", bad, "--time", "0", "-o", tmp_path / "posed.glb")
    assert code == 0 and err.count("dqtool: warning:") == 1 and "normalised" in err, err
    code, _, err = run_cli("pose", bad, "--time", "0", "--method", "nope", "-o", tmp_path / "again.glb")
    assert code == 2 and len(err.strip().splitlines()) == 1 and "warning" not in err, err


def test_a_newline_in_a_file_name_does_not_split_the_message(run_cli, tmp_path):
    code, _, err = run_cli("inspect", tmp_path / "a\nb.glb")
    assert code == 2 and err.strip().splitlines() == [f"dqtool: {tmp_path}/a\\nb.glb: no such file"], err
