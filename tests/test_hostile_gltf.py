"""Hostile and broken glTF (the reader's gate): wrong types, indices out of range, unknown enums,
non-finite numbers, decreasing key times, zero rotations, singular inverse binds, unusable weights, broken GLB
containers, deep nesting, oversized data URIs and the ``--max-memory`` ceiling.

Each refusal: exit code 2, exactly one stderr line naming the file and the object, nothing written.  Each repair
(a rotation that is not unit length) is one warning line, and the output written from the repaired file passes the
Khronos validator with no error the input did not have.  Every broken file is made here, in ``tmp_path``, by
editing the JSON or the binary buffer of a small glTF that dqtool's writer produced from the procedural bent
cylinder (accessors: 0 POSITION, 1 NORMAL, 2 JOINTS_0, 3 WEIGHTS_0, 4 indices, 5 inverse binds, 6 key times,
7 rotation keys; nodes: 0 root, 1 elbow, 2 tip, 3 the mesh).
"""

from __future__ import annotations

import json
import shutil
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
from gltf_validator import errors, validate_many, validator_available
from test_hostile_inputs import edit, made_rig  # noqa: F401, F811  (made_rig: the small glTF every case here edits)

POSITION, NORMAL, JOINTS, WEIGHTS, INDICES, INVERSE_BINDS, KEY_TIMES, ROTATIONS = range(8)


@pytest.fixture
def rig(made_rig, tmp_path) -> Path:  # noqa: F811  (the fixture imported above)
    """``tmp_path/asset/rig.gltf`` with its ``rig.bin``, and an empty ``tmp_path/out`` for outputs."""
    shutil.copytree(made_rig, tmp_path / "asset")
    (tmp_path / "out").mkdir()
    return tmp_path / "asset" / "rig.gltf"


def put_floats(gltf: Path, accessor: int, row: int, values) -> Path:
    """Overwrite element ``row`` of float accessor ``accessor`` in the buffer file."""
    doc = json.loads(gltf.read_text())
    info = doc["accessors"][accessor]
    view = doc["bufferViews"][info["bufferView"]]
    values = np.asarray(values, dtype=np.float32).reshape(-1)
    at = view.get("byteOffset", 0) + info.get("byteOffset", 0) + row * view.get("byteStride", 4 * len(values))
    data = bytearray((gltf.parent / "rig.bin").read_bytes())
    data[at : at + 4 * len(values)] = values.tobytes()
    (gltf.parent / "rig.bin").write_bytes(bytes(data))
    return gltf


def refused(run_cli, gltf: Path, *args: str, command: str = "convert", after: tuple = ()) -> str:
    """Run ``dqtool ARGS COMMAND GLTF AFTER`` (convert: into ``out/``); check the contract of a refusal; return the
    line without its ``dqtool: FILE:`` start."""
    out = gltf.parent.parent / "out"
    extra = [str(out / "copy.glb")] if command == "convert" else [str(a) for a in after]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, _, stderr = run_cli(*args, command, str(gltf), *extra)
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"dqtool: {gltf}: ") and "Traceback" not in stderr
    assert not any(out.iterdir()), "nothing may be written"
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], "no raw numpy warning"
    return lines[0].removeprefix(f"dqtool: {gltf}: ")


# ----------------------------------------------------------------------------------------- types and indices

STRUCTURE = {
    "nodes not a list": (lambda d: d.update(nodes=5), "nodes must be a list of objects, got a number"),
    "node not an object": (lambda d: d["nodes"].__setitem__(1, 7), "node 1 must be an object, got a number 7"),
    "node mesh out of range": (
        lambda d: d["nodes"][3].update(mesh=9),
        "node 3 'cylinder': mesh 9 does not exist (the file has 1 mesh)",
    ),
    "node skin a string": (
        lambda d: d["nodes"][3].update(skin="0"),
        "node 3 'cylinder': skin '0' is not an index (an integer >= 0)",
    ),
    "child out of range": (
        lambda d: d["nodes"][0].update(children=[1, 40]),
        "node 0 'root': node 40 in children does not exist (the file has 4 nodes)",
    ),
    "children not a list": (
        lambda d: d["nodes"][0].update(children=1),
        "node 0 'root': children must be a list of indices, got a number",
    ),
    "node name not a string": (
        lambda d: d["nodes"][2].update(name=["tip"]),
        "node 2: name must be a string, got a list",
    ),
    "translation of strings": (
        lambda d: d["nodes"][1].update(translation=["0", 4, 0]),
        "node 1 'elbow': translation must be 3 numbers, got ['0', 4, 0]",
    ),
    "rotation of three": (
        lambda d: d["nodes"][1].update(rotation=[0, 0, 1]),
        "node 1 'elbow': rotation must be 4 numbers, got [0, 0, 1]",
    ),
    "boolean scale": (
        lambda d: d["nodes"][1].update(scale=[True, 1, 1]),
        "node 1 'elbow': scale must be 3 numbers, got [True, 1, 1]",
    ),
    "matrix of 12": (
        lambda d: d["nodes"][2].update(matrix=[1.0] * 12),
        "node 2 'tip': matrix must be 16 numbers, got [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1...",
    ),
    "default scene out of range": (
        lambda d: d.update(scene=3, scenes=[{"nodes": [0]}]),
        "the default scene: scene 3 does not exist (the file has 1 scene)",
    ),
    "scene node out of range": (
        lambda d: d.update(scenes=[{"nodes": [0, 99]}]),
        "scene 0: node 99 in nodes does not exist (the file has 4 nodes)",
    ),
    "skeleton out of range": (
        lambda d: d["skins"][0].update(skeleton=99),
        "skin 0 'cylinder': skeleton 99 does not exist (the file has 4 nodes)",
    ),
    "inverse binds not an index": (
        lambda d: d["skins"][0].update(inverseBindMatrices=[5]),
        "skin 0 'cylinder': inverseBindMatrices [5] is not an index (an integer >= 0)",
    ),
    "indices out of range": (
        lambda d: d["meshes"][0]["primitives"][0].update(indices=80),
        "mesh 0 primitive 0: indices 80 does not exist (the file has 8 accessors)",
    ),
    "attribute out of range": (
        lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=-1),
        "mesh 0 primitive 0: attributes NORMAL accessor -1 does not exist (the file has 8 accessors)",
    ),
    "attributes a list": (
        lambda d: d["meshes"][0]["primitives"][0].update(attributes=[0]),
        "mesh 0 primitive 0: attributes must be an object, got a list",
    ),
    "primitive not an object": (
        lambda d: d["meshes"][0].update(primitives=[4]),
        "mesh 0 primitive 0 must be an object, got a number",
    ),
    "target not an object": (
        lambda d: d["meshes"][0]["primitives"][0].update(targets=[[0]]),
        "mesh 0 primitive 0: target 0 must be an object, got a list",
    ),
    "material out of range": (
        lambda d: d["meshes"][0]["primitives"][0].update(material=0),
        "mesh 0 primitive 0: material 0 does not exist (the file has 0 materials)",
    ),
    "extensions required not names": (
        lambda d: d.update(extensionsRequired=5),
        "extensionsRequired must be a list of extension names (strings), got 5",
    ),
    "interpolation unknown": (
        lambda d: d["animations"][0]["samplers"][0].update(interpolation="BEZIER"),
        "animation 0 'bend' sampler 0: interpolation 'BEZIER' is not one of STEP, LINEAR, CUBICSPLINE",
    ),
    "sampler input missing": (
        lambda d: d["animations"][0]["samplers"][0].pop("input"),
        "animation 0 'bend' sampler 0: has no input",
    ),
    "channel sampler out of range": (
        lambda d: d["animations"][0]["channels"][0].update(sampler=3),
        "animation 0 'bend' channel 0: sampler 3 does not exist (the animation has 1)",
    ),
    "channel target node out of range": (
        lambda d: d["animations"][0]["channels"][0]["target"].update(node=44),
        "animation 0 'bend' channel 0 target: node 44 does not exist (the file has 4 nodes)",
    ),
    "channel target path a number": (
        lambda d: d["animations"][0]["channels"][0]["target"].update(path=3),
        "animation 0 'bend' channel 0: target path must be a string, got 3",
    ),
    "channel target missing": (
        lambda d: d["animations"][0]["channels"][0].pop("target"),
        "animation 0 'bend' channel 0: target must be an object, got null",
    ),
    "samplers not objects": (
        lambda d: d["animations"][0].update(samplers=[1]),
        "animation 0 'bend': samplers must be a list of objects, got [1]",
    ),
    "component type unknown": (
        lambda d: d["accessors"][NORMAL].update(componentType=5127),
        "accessor 1: unknown componentType 5127",
    ),
    "accessor type unknown": (lambda d: d["accessors"][NORMAL].update(type="VEC5"), "accessor 1: unknown type 'VEC5'"),
    "sparse indices a list": (
        lambda d: d["accessors"][NORMAL].update(sparse={"count": 1, "indices": [0], "values": {"bufferView": 0}}),
        "accessor 1: sparse indices and values must be objects",
    ),
    "component type a list": (
        lambda d: d["accessors"][NORMAL].update(componentType=[5126]),
        "accessor 1: unknown componentType [5126]",
    ),
    "accessor type an object": (
        lambda d: d["accessors"][NORMAL].update(type={"VEC3": 1}),
        "accessor 1: unknown type {'VEC3': 1}",
    ),
    "null children": (
        lambda d: d["nodes"][0].update(children=None),
        "node 0 'root': children is null; leave it out or give it a value",
    ),
    "null translation": (
        lambda d: d["nodes"][1].update(translation=None),
        "node 1 'elbow': translation is null; leave it out or give it a value",
    ),
    "null nodes": (lambda d: d.update(nodes=None), "the document: nodes is null; leave it out or give it a value"),
    "null attribute": (
        lambda d: d["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=None),
        "mesh 0 primitive 0: attributes: NORMAL is null; leave it out or give it a value",
    ),
    "null sampler output": (
        lambda d: d["animations"][0]["samplers"][0].update(output=None),
        "animation 0 'bend' sampler 0: output is null; leave it out or give it a value",
    ),
    "null target node": (
        lambda d: d["animations"][0]["channels"][0]["target"].update(node=None),
        "animation 0 'bend' channel 0 target: node is null; leave it out or give it a value",
    ),
    "mesh weights miscounted": (
        lambda d: d["meshes"][0].update(weights=[0.5]),
        "mesh 0 'cylinder': 1 weights for 0 morph targets",
    ),
}


@pytest.mark.parametrize("case", sorted(STRUCTURE))
def test_a_wrong_type_index_or_enum_is_refused(run_cli, rig, case):
    change, message = STRUCTURE[case]
    assert refused(run_cli, edit(rig, change)) == message


@pytest.mark.parametrize("mode", [99, -1, 7, "4", 4.0])
def test_an_unknown_primitive_mode_is_refused_saying_what_dqtool_needs(run_cli, rig, mode):
    line = refused(run_cli, edit(rig, lambda d: d["meshes"][0]["primitives"][0].update(mode=mode)))
    assert line.startswith(f"mesh 0 primitive 0: mode {mode!r} is not a glTF primitive mode (0 points, 1 lines, ")
    assert line.endswith("dqtool skins the vertices of any of them and needs triangles (4, 5 or 6) for surface checks")


@pytest.mark.parametrize("mode", [0, 1, 5, 6])
def test_the_other_primitive_modes_are_read(run_cli, rig, mode):
    code, _, stderr = run_cli("inspect", edit(rig, lambda d: d["meshes"][0]["primitives"][0].update(mode=mode)))
    assert code == 0, stderr


# ------------------------------------------------------------------------------------------ finite numbers


def with_number(gltf: Path, number: str) -> Path:
    """The elbow's translation with ``number`` as its y, spelled as given."""
    edit(gltf, lambda d: d["nodes"][1].update(translation=[0, "NUMBER", 0]))
    gltf.write_text(gltf.read_text().replace('"NUMBER"', number))
    return gltf


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_a_bare_nan_or_infinity_in_the_json_is_refused(run_cli, rig, token):
    line = refused(run_cli, with_number(rig, token))
    assert line.startswith(f"invalid JSON: {token} at line ")
    assert line.endswith("is not a finite number (glTF numbers must be finite)")


@pytest.mark.parametrize("number", ["1e999", "-2E+400", "9" * 400 + ".5"])
def test_a_json_number_too_large_for_a_float_is_refused(run_cli, rig, number):
    line = refused(run_cli, with_number(rig, number))
    assert line.startswith(f"invalid JSON: {number[:30]}") and "is not a finite number" in line


def test_an_integer_too_large_for_a_float_is_refused(run_cli, rig):
    assert refused(run_cli, with_number(rig, "9" * 400)).startswith(
        "node 1 'elbow': translation must be 3 numbers, got [0, 9999"
    )


VERTEX_VALUES = {
    "NaN normal": (
        NORMAL,
        5,
        [np.nan, 0, 1],
        "mesh 0 primitive 0: NORMAL accessor 1 has a non-finite value at vertex 5 (NaN or infinity)",
    ),
    "infinite position": (
        POSITION,
        2,
        [0, np.inf, 0],
        "mesh 0 primitive 0: POSITION accessor 0 has a non-finite value at vertex 2 (NaN or infinity)",
    ),
    "NaN weight": (
        WEIGHTS,
        7,
        [np.nan, 0, 0, 0],
        "mesh 0 primitive 0: WEIGHTS_0 accessor 3 has a non-finite value at vertex 7 (NaN or infinity)",
    ),
    "negative weight": (
        WEIGHTS,
        3,
        [1.5, -0.5, 0, 0],
        "mesh 0 primitive 0: WEIGHTS_0 accessor 3: 1 vertex have a "
        "negative or non-finite weight (first: vertex 3, -0.5)",
    ),
}


@pytest.mark.parametrize("case", sorted(VERTEX_VALUES))
def test_a_bad_vertex_value_is_refused(run_cli, rig, case):
    accessor, row, values, message = VERTEX_VALUES[case]
    assert refused(run_cli, put_floats(rig, accessor, row, values)) == message


def test_vertices_with_no_weight_are_refused_with_the_first_and_how_many(run_cli, rig):
    for row in (4, 9, 11):
        put_floats(rig, WEIGHTS, row, [0, 0, 0, 0])
    assert refused(run_cli, rig, command="inspect") == (
        "mesh 0 primitive 0: WEIGHTS_0 accessor 3: 3 vertices have no weight above 0, so no joint moves them "
        "(first: vertex 4)"
    )


def test_a_joint_index_beyond_the_skin_names_the_first_vertex(run_cli, rig):
    data = bytearray((rig.parent / "rig.bin").read_bytes())
    doc = json.loads(rig.read_text())
    view = doc["bufferViews"][doc["accessors"][JOINTS]["bufferView"]]
    data[view["byteOffset"] + 4 * 6 + 2] = 9  # vertex 6, third slot
    (rig.parent / "rig.bin").write_bytes(bytes(data))
    assert refused(run_cli, rig) == (
        "mesh 0 primitive 0: JOINTS_0 accessor 2 holds joint index 9 but skin 0 "
        "(node 3) has 3 joints (1 vertex so, first: vertex 6)"
    )


def test_a_non_finite_inverse_bind_matrix_names_the_skin_and_joint(run_cli, rig):
    put_floats(rig, INVERSE_BINDS, 1, [np.nan] + [0.0] * 15)
    assert refused(run_cli, rig) == (
        "skin 0 'cylinder': inverseBindMatrices accessor 5: the inverse bind matrix of "
        "joint 1 (node 1 'elbow') holds NaN or infinity (1 joint so)"
    )


@pytest.mark.parametrize("matrix", [[0.0] * 16, [1, 0, 0, 0, 2, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]], ids=["zero", "flat"])
def test_a_singular_inverse_bind_matrix_names_the_skin_and_joint(run_cli, rig, matrix):
    put_floats(rig, INVERSE_BINDS, 2, matrix)
    assert refused(run_cli, rig) == (
        "skin 0 'cylinder': inverseBindMatrices accessor 5: the inverse bind matrix of "
        "joint 2 (node 2 'tip') is singular (zero or flat scale), so it gives no bind "
        "pose (1 joint so)"
    )


# ---------------------------------------------------------------------------------------- key times, rotations

KEY_TIMES_CASES = {
    "decreasing": (
        [0.0, 2.0, 1.0],
        "animation 0 'bend' sampler 0: input accessor 6: key 2 (1 s) is not after key 1 "
        "(2 s); key times must increase strictly (1 such keys)",
    ),
    "repeated": (
        [0.0, 1.0, 1.0],
        "animation 0 'bend' sampler 0: input accessor 6: key 2 (1 s) is not after key 1 "
        "(1 s); key times must increase strictly (1 such keys)",
    ),
    "NaN": (
        [0.0, np.nan, 2.0],
        "animation 0 'bend' sampler 0: input accessor 6 has a non-finite value at key 1 (NaN or infinity)",
    ),
    "infinite": (
        [0.0, 1.0, np.inf],
        "animation 0 'bend' sampler 0: input accessor 6 has a non-finite value at key 2 (NaN or infinity)",
    ),
    "negative": (
        [-1.0, 1.0, 2.0],
        "animation 0 'bend' sampler 0: input accessor 6: key 0 is at -1 s; key times must be >= 0",
    ),
}


@pytest.mark.parametrize("case", sorted(KEY_TIMES_CASES))
@pytest.mark.parametrize("command", ["convert", "pose"])
def test_bad_key_times_are_refused_naming_the_file(run_cli, rig, case, command):
    times, message = KEY_TIMES_CASES[case]
    put_floats(rig, KEY_TIMES, 0, times)
    after = ("--time", "0.5", "-o", rig.parent.parent / "out" / "pose.npy") if command == "pose" else ()
    assert refused(run_cli, rig, command=command, after=after) == message


def test_no_key_times_are_refused(run_cli, rig):
    edit(rig, lambda d: d["accessors"][KEY_TIMES].update(count=0))
    assert refused(run_cli, rig) == "animation 0 'bend' sampler 0: input accessor 6 has no key times"


def test_huge_key_times_are_read_and_bake_refuses_the_frames(run_cli, rig):
    put_floats(rig, KEY_TIMES, 0, [0.0, 1e30, 2e30])
    code, _, stderr = run_cli("inspect", rig)
    assert code == 0, stderr
    line = refused(run_cli, rig, command="bake", after=("-o", rig.parent.parent / "out" / "baked.glb"))
    assert "above the ceiling of 100000 a bake samples" in line


def test_a_zero_rotation_key_is_refused(run_cli, rig):
    put_floats(rig, ROTATIONS, 1, [0, 0, 0, 0])
    assert refused(run_cli, rig) == (
        "animation 0 'bend' sampler 0: output accessor 7 key 1: rotation "
        "[0.0, 0.0, 0.0, 0.0] is zero or not finite, so it is no rotation"
    )


@pytest.mark.parametrize("rotation", [[0, 0, 0, 0], [-0.0, 0, -0.0, 0]], ids=["zero", "negative zero"])
def test_a_zero_node_rotation_is_refused(run_cli, rig, rotation):
    line = refused(run_cli, edit(rig, lambda d: d["nodes"][2].update(rotation=rotation)))
    assert line.startswith(f"node 2 'tip': rotation {[float(x) for x in rotation]}") and line.endswith(
        "is zero or not finite, so it is no rotation"
    )


def test_a_projective_node_matrix_is_refused(run_cli, rig):
    matrix = [1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0, 0, 4, 0, 1]  # column-major: m[3] is the last row's first entry
    line = refused(run_cli, edit(rig, lambda d: d["nodes"][2].update(matrix=matrix)))
    assert (
        line == "node 2 'tip': matrix is not a transform glTF allows: its last row is [0.5, 0.0, 0.0, 1.0], not 0 0 0 1"
    )


def converted(run_cli, gltf: Path) -> tuple[Path, list[str]]:
    """Convert ``gltf`` into ``out/copy.glb``; the output and the warning lines (exit code 0 checked)."""
    out = gltf.parent.parent / "out" / "copy.glb"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        code, _, stderr = run_cli("convert", gltf, out)
    assert code == 0, stderr
    assert not [w for w in caught if issubclass(w.category, RuntimeWarning)]
    return out, [line for line in stderr.strip().splitlines() if "warning" in line]


@pytest.mark.skipif(not validator_available(), reason="needs node and npm install")
def test_non_unit_rotations_are_normalised_with_one_warning_and_the_output_validates(run_cli, rig):
    from dqtool.io.gltf import read_gltf

    edit(rig, lambda d: (d["nodes"][1].update(rotation=[0, 0, 0, 2]), d["nodes"][2].update(rotation=[0, 0.5, 0, 0])))
    put_floats(rig, ROTATIONS, 0, [0, 0, 0, 3])
    put_floats(rig, ROTATIONS, 2, [0, 0, 0.2, 0.1])
    out, lines = converted(run_cli, rig)
    assert lines == [
        f"dqtool: warning: {rig}: 4 rotations that were not unit quaternions normalised (first: node 1 'elbow', "
        "length 2)"
    ]
    asset = read_gltf(out)
    np.testing.assert_allclose(np.linalg.norm(asset.nodes.rotation, axis=1), 1.0, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(asset.animations[0].channels[0].values, axis=1), 1.0, atol=1e-6)
    before, after = validate_many([rig, out])
    assert set(errors(after)) - set(errors(before)) == set(), errors(after)
    assert not errors(after)


def test_rotation_keys_a_little_off_unit_are_kept_as_they_are(run_cli, rig):
    from dqtool.io.gltf import read_gltf

    key = np.array([0, 0, 0.6, 0.8]) * 1.0004  # inside the keys' tolerance, outside the nodes'
    put_floats(rig, ROTATIONS, 1, key)
    asset = read_gltf(rig)
    assert asset.passthrough["warnings"] == ()
    np.testing.assert_allclose(asset.animations[0].channels[0].values[1], key.astype(np.float32))


# ----------------------------------------------------------------------------------------- the GLB container


@pytest.fixture
def glb(rig) -> Path:
    from dqtool.io.gltf import read_gltf, write_gltf

    path = rig.parent / "rig.glb"
    write_gltf(read_gltf(rig), path)
    return path


def glb_with(glb: Path, change) -> Path:
    data = bytearray(glb.read_bytes())
    change(data)
    glb.write_bytes(bytes(data))
    return glb


GLB_CASES = {
    "wrong magic": (
        lambda d: d.__setitem__(slice(0, 4), b"glTX"),
        "not a GLB file: it starts with b'glTX', a GLB starts with b'glTF'",
    ),
    "version 1": (
        lambda d: d.__setitem__(slice(4, 8), struct.pack("<I", 1)),
        "GLB version 1 is not supported (only 2)",
    ),
    "trailing bytes": (lambda d: d.extend(b"\0" * 8), "invalid GLB: the header says {n} bytes, the file has {m}"),
    "header too short": (
        lambda d: d.__setitem__(slice(8, 12), struct.pack("<I", len(d) - 4)),
        "invalid GLB: the header says {n} bytes, the file has {m}",
    ),
    "first chunk binary": (
        lambda d: d.__setitem__(slice(16, 20), b"BIN\0"),
        "invalid GLB: the first chunk must be JSON, it is b'BIN\\x00'",
    ),
    "chunk past the end": (
        lambda d: d.__setitem__(slice(12, 16), struct.pack("<I", len(d))),
        "truncated GLB: chunk 0 (b'JSON') says {size} bytes, {left} are left in the file",
    ),
    "two binary chunks": (
        lambda d: (
            d.extend(struct.pack("<I4s", 4, b"BIN\0") + b"\0" * 4),
            d.__setitem__(slice(8, 12), struct.pack("<I", len(d))),
        ),
        "invalid GLB: a GLB has at most one BIN chunk, right after the JSON chunk",
    ),
    "a lone header": (
        lambda d: (d.__delitem__(slice(12, None)), d.__setitem__(slice(8, 12), struct.pack("<I", 12))),
        "invalid GLB: the first chunk must be JSON, it is missing",
    ),
    "eleven bytes": (
        lambda d: d.__delitem__(slice(11, None)),
        "not a GLB file: 11 bytes, less than the 12-byte GLB header",
    ),
}


@pytest.mark.parametrize("case", sorted(GLB_CASES))
def test_a_broken_glb_container_says_what_is_wrong(run_cli, glb, case):
    change, message = GLB_CASES[case]
    glb_with(glb, change)
    data = glb.read_bytes()
    fields = {"m": len(data)}
    if len(data) >= 12:
        fields["n"] = struct.unpack_from("<I", data, 8)[0]
    if len(data) >= 20:
        fields["size"] = struct.unpack_from("<I", data, 12)[0]
        fields["left"] = len(data) - 20
    assert refused(run_cli, glb, command="inspect") == message.format(**fields)


def test_a_json_file_named_glb_is_not_read_as_json(run_cli, rig):
    named = rig.with_suffix(".glb")
    shutil.copy(rig, named)
    start = named.read_bytes()[:4]
    assert (
        refused(run_cli, named, command="inspect")
        == f"not a GLB file: it starts with {start!r}, a GLB starts with b'glTF'"
    )


def test_a_gltf_that_is_not_utf8_says_so(run_cli, rig):
    rig.write_bytes(b"\xff\xfe" + rig.read_bytes())
    assert refused(run_cli, rig).startswith("not a glTF file: the JSON is not UTF-8 (invalid start byte at byte 0)")


# --------------------------------------------------------------------------------------- nesting, data URIs


@pytest.mark.parametrize("depth", [600, 100_000])
def test_deeply_nested_json_is_one_line(run_cli, rig, depth):
    text = rig.read_text()
    rig.write_text(text[:-1] + ', "extras": ' + "[" * depth + "]" * depth + "}")
    assert refused(run_cli, rig) == "invalid glTF: the JSON nests lists or objects too deeply to be read"


def embedded(rig: Path, payload_bytes: int | None = None) -> Path:
    """The rig with its buffer as a base64 data URI (of ``payload_bytes`` zero bytes instead, when given)."""
    import base64

    data = (rig.parent / "rig.bin").read_bytes() if payload_bytes is None else b"\0" * payload_bytes
    uri = "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    return edit(rig, lambda d: d["buffers"][0].update(uri=uri))


def test_an_embedded_buffer_is_read(run_cli, rig):
    code, _, stderr = run_cli("inspect", embedded(rig))
    assert code == 0, stderr


def test_a_data_uri_larger_than_its_byte_length_is_refused_before_decoding(run_cli, rig, monkeypatch):
    import base64

    length = json.loads(rig.read_text())["buffers"][0]["byteLength"]
    embedded(rig, length * 4)
    monkeypatch.setattr(base64, "b64decode", lambda *a, **k: pytest.fail("decoded"))
    assert refused(run_cli, rig) == (
        f"buffer 0: the data URI holds {length * 4} bytes, more than the buffer's byteLength {length}"
    )


def test_a_data_uri_above_the_memory_ceiling_is_refused_before_decoding(run_cli, rig, monkeypatch):
    import base64

    embedded(rig)
    length = json.loads(rig.read_text())["buffers"][0]["byteLength"]
    monkeypatch.setattr(base64, "b64decode", lambda *a, **k: pytest.fail("decoded"))
    line = refused(run_cli, rig, "--max-memory", str(rig.stat().st_size * 3 + length // 2))
    assert line.startswith(f"buffer 0 (byteLength {length}) (with what the file needed before) needs about ")
    assert line.endswith("(raise it with dqtool --max-memory SIZE)")


# ----------------------------------------------------------------------------------------------- --max-memory


def test_max_memory_refuses_saying_the_estimate_the_ceiling_and_how_to_raise_it(run_cli, rig):
    size = rig.stat().st_size
    line = refused(run_cli, rig, "--max-memory", "1KiB", command="inspect")
    assert line == (
        f"reading the file ({size} bytes) needs about {size * 3 / 1024:.3g} KiB of memory, above the "
        "ceiling of 1 KiB (raise it with dqtool --max-memory SIZE)"
    )


def test_max_memory_gates_an_external_buffer_before_it_is_read(run_cli, rig):
    length = json.loads(rig.read_text())["buffers"][0]["byteLength"]
    edit(rig, lambda d: d["buffers"][0].update(byteLength=length * 1000))
    line = refused(run_cli, rig, "--max-memory", "1MB", command="inspect")
    assert line.startswith(f"buffer 0 (byteLength {length * 1000}) (with what the file needed before) needs about")


def test_max_memory_is_enough_for_a_normal_read(run_cli, rig):
    code, _, stderr = run_cli("--max-memory", "50MB", "inspect", rig)
    assert code == 0, stderr


@pytest.mark.parametrize("size", ["lots", "4XB", "0", "-5MB", ""])
def test_a_bad_max_memory_is_a_usage_error(run_cli, rig, size):
    code, _, stderr = run_cli("--max-memory", size, "inspect", rig)
    assert code == 2 and len(stderr.strip().splitlines()) == 1 and "--max-memory" in stderr, stderr


def test_sizes_are_parsed_in_both_kinds_of_units():
    from dqtool.io.memory import parse_size

    assert parse_size("4GiB") == 4 << 30
    assert parse_size("500MB") == 500_000_000
    assert parse_size("1.5 kib") == 1536
    assert parse_size("123") == 123


def test_the_default_ceiling_is_half_the_physical_memory():
    import os

    from dqtool.io import memory

    assert memory.default_ceiling() == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2


def test_max_memory_reaches_the_batch_workers(run_cli, rig):
    second = rig.parent / "second.gltf"
    shutil.copy(rig, second)
    code, out, stderr = run_cli("--max-memory", "1KiB", "validate", rig, second, "--jobs", "2", "--format", "json")
    reports = [json.loads(line) for line in out.splitlines()]
    assert code == 1 and stderr == "" and len(reports) == 2, stderr  # validate reports what the reader refuses
    for report in reports:
        assert [f["code"] for f in report["findings"] if "above the ceiling of 1 KiB" in f["message"]] == ["DQ105"]


# ------------------------------------------------------------------------------------------------ no warnings


@pytest.mark.parametrize("change", ["zero normals", "zero node scale", "zero node matrix"])
def test_degenerate_but_valid_values_give_no_raw_numpy_warning(run_cli, rig, change):
    if change == "zero normals":
        for row in range(6):
            put_floats(rig, NORMAL, row, [0, 0, 0])
    elif change == "zero node scale":
        edit(rig, lambda d: d["nodes"][2].update(scale=[0, 0, 0]))
    else:
        edit(rig, lambda d: d["nodes"][2].update(matrix=[0.0] * 15 + [1.0]))
    out = rig.parent.parent / "out"
    for args in (
        ["inspect", rig],
        ["validate", rig],
        ["pose", rig, "--time", "0.5", "-o", out / "p.npy"],
        ["bake", rig, "-o", out / "b.glb"],
        ["radii", rig, "-o", out / "r.glb"],
    ):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code, _, stderr = run_cli(*args)
        assert code in (0, 1), stderr
        assert "RuntimeWarning" not in stderr and not [w for w in caught if issubclass(w.category, RuntimeWarning)]


HUGE_VALUES = {
    "position": (
        lambda g: put_floats(g, POSITION, 1, [3e38, 3e38, 3e38]),
        "mesh 0 primitive 0: POSITION accessor 0 has the value 3e+38 at vertex 1, beyond the 1e+15 dqtool "
        "computes with (its squares and products would overflow)",
    ),
    "weight": (
        lambda g: put_floats(g, WEIGHTS, 2, [3e38, 3e38, 0, 0]),
        "mesh 0 primitive 0: WEIGHTS_0 accessor 3 has the value 3e+38 at vertex 2, beyond the 1e+15 dqtool "
        "computes with (its squares and products would overflow)",
    ),
    "inverse bind": (
        lambda g: put_floats(g, INVERSE_BINDS, 1, [3e38, 0, 0, 0, 0, 3e38, 0, 0, 0, 0, 3e38, 0, 0, 0, 0, 1]),
        "skin 0 'cylinder': inverseBindMatrices accessor 5: the inverse bind matrix of joint 1 (node 1 "
        "'elbow') holds a value beyond the 1e+15 dqtool computes with (1 joint so)",
    ),
    "rotation key": (
        lambda g: put_floats(g, ROTATIONS, 1, [3e38, 3e38, 0, 0]),
        "animation 0 'bend' sampler 0: output accessor 7 has the value 3e+38 at element 1, beyond the "
        "1e+15 dqtool computes with (its squares and products would overflow)",
    ),
    "node translation": (
        lambda g: edit(g, lambda d: d["nodes"][1].update(translation=[0, 1e308, 0])),
        "node 1 'elbow': translation [0.0, 1e+308, 0.0] is beyond the 1e+15 dqtool computes with",
    ),
    "node matrix": (
        lambda g: edit(g, lambda d: d["nodes"][2].update(matrix=[1e20] + [0] * 14 + [1])),
        "node 2 'tip': matrix holds a value beyond the 1e+15 dqtool computes with",
    ),
}


@pytest.mark.parametrize("case", sorted(HUGE_VALUES))
@pytest.mark.parametrize("command", ["convert", "validate", "radii"])
def test_a_value_too_large_to_compute_with_is_refused_before_any_numpy_warning(run_cli, rig, case, command):
    change, message = HUGE_VALUES[case]
    change(rig)
    if command == "validate":  # what the reader refuses is validate's finding, said the same way
        code, out, stderr = run_cli("validate", "--format", "json", rig)
        assert (code, stderr) == (1, "")
        assert [f["message"] for f in json.loads(out)["findings"] if f["code"] == "DQ104"] == [message]
        return
    after = ("-o", rig.parent.parent / "out" / "r.glb") if command == "radii" else ()
    assert refused(run_cli, rig, command=command, after=after) == message


def test_a_huge_but_usable_node_rotation_is_normalised(run_cli, rig):
    from dqtool.io.gltf import read_gltf

    edit(rig, lambda d: d["nodes"][1].update(rotation=[1e300, 1e300, 0, 0]))
    out, lines = converted(run_cli, rig)
    assert lines == [
        f"dqtool: warning: {rig}: 1 rotations that were not unit quaternions normalised (first: node 1 "
        "'elbow', length 1.41421e+300)"
    ]
    np.testing.assert_allclose(read_gltf(out).nodes.rotation[1], [0.5**0.5, 0.5**0.5, 0, 0])


def test_more_primitives_than_the_ceiling_are_refused_before_any_is_read(run_cli, rig):
    from dqtool.io.gltf.gate import MAX_PRIMITIVES

    def many(doc):
        doc["meshes"] = [doc["meshes"][0]] * (MAX_PRIMITIVES + 1)

    line = refused(run_cli, edit(rig, many), command="inspect")
    assert f"{MAX_PRIMITIVES + 1} meshes hold {MAX_PRIMITIVES + 1} primitives, above the {MAX_PRIMITIVES}" in line


def test_more_animations_than_the_ceiling_are_refused(run_cli, rig):
    from dqtool.io.gltf.gate import MAX_ANIMATIONS

    def many(doc):
        doc["animations"] = [doc["animations"][0]] * (MAX_ANIMATIONS + 1)

    line = refused(run_cli, edit(rig, many), command="inspect")
    assert line == f"{MAX_ANIMATIONS + 1} animations, above the {MAX_ANIMATIONS} dqtool reads (split the file)"


def test_a_skin_joint_beyond_any_integer_numpy_holds_is_named(run_cli, rig):
    line = refused(run_cli, edit(rig, lambda doc: doc["skins"][0]["joints"].__setitem__(0, 1 << 63)), command="inspect")
    assert line.startswith(f"skin 0: joint node {1 << 63} does not exist")
