"""Blender as an outside oracle: import glTF files into Blender 3.x and report what it built and how it deforms.

This file is both halves of the bridge:

- Run by Blender (``blender -b --factory-startup --python blender_oracle.py -- JOB.json OUT.json``) it imports each
  file the job lists into an empty scene, optionally switches every armature modifier's "Preserve Volume" (Blender's
  dual quaternion skinning) on or off, evaluates the depsgraph at the requested frames and writes, per mesh object,
  its shape keys, the action on its shape keys, its modifiers and its evaluated world-space vertices as JSON.
- Imported by the tests (no ``bpy`` there), :func:`run_blender` writes the job, runs Blender once and returns the
  parsed results, so one Blender start (about 2 s) serves many checks.

A job is ``{"imports": [{"path": str, "fps": int, "frames": [float, ...], "preserve_volume": bool | None}, ...]}``:
each import gets a fresh empty scene; ``preserve_volume`` None leaves the armature modifiers as imported (off).

What Blender's glTF importer (3.4) does, as the tests rely on it:

- Axes: glTF +Y up becomes Blender +Z up, glTF ``(x, y, z)`` -> Blender ``(x, -z, y)``; vertices are reported back
  in glTF axes here, so both sides compare in the same frame.
- Time: a key at ``t`` seconds lands on Blender frame ``t * scene.render.fps`` (the fps the scene has when the
  importer runs; ``fps_base`` is ignored, no +1 offset, frame range untouched).  The job's ``fps`` is set on the
  scene before the import, and fractional frames are evaluated as ``frame_set(floor(f), subframe=f - floor(f))``.
- Vertex order: each primitive keeps the vertices its indices reference, in ascending index order
  (``np.unique(indices)``), primitives concatenated; vertices are not merged (``merge_vertices`` defaults off).
- Skin weights become vertex groups added slot by slot (``JOINTS_0`` x..w, then ``JOINTS_1``); a joint listed
  twice in one vertex keeps its last weight (``REPLACE``), not the sum.
- Morph weights animation goes on an action of the mesh's shape-key datablock (``id_root == "KEY"``), with one
  fcurve per target on ``key_blocks["NAME"].value``; glTF STEP becomes CONSTANT keys.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

BLENDER = shutil.which("blender")
TIMEOUT_SECONDS = 120


# ============================================================================================ the test side (no bpy)


def run_blender(job: dict[str, Any], timeout: float = TIMEOUT_SECONDS) -> dict[str, Any]:
    """Run one headless Blender on ``job`` (see the module docstring) and return its JSON results.

    Returns:
        ``{"blender": version string, "imports": [one result per job import, same order]}``; each import result is
        ``{"path", "scene_fps", "frame_start", "frame_end", "actions": [names], "meshes": [mesh results]}`` and each
        mesh result is ``{"name", "vertex_count", "rest": (N*3,) floats, "shape_keys": [names],
        "shape_key_action": name | None, "shape_key_action_root": "KEY" | None, "shape_key_fcurves": [data paths],
        "shape_key_interpolations": [names], "modifiers": [{"type", "object", "preserve_volume"}],
        "frames": [(N*3,) floats per job frame]}``; "rest" is the mesh data as imported, "frames" the evaluated
        mesh in world space; both in glTF axes.

    Raises:
        RuntimeError: Blender is missing or exited with an error (the message ends with its output).
    """
    if BLENDER is None:
        raise RuntimeError("blender is not on PATH")
    with tempfile.TemporaryDirectory(prefix="dq_blender_") as folder:
        job_path, out_path = Path(folder) / "job.json", Path(folder) / "out.json"
        job_path.write_text(json.dumps(job))
        command = [
            BLENDER,
            "-b",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
            str(Path(__file__)),
            "--",
            str(job_path),
            str(out_path),
        ]
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=False)
        if done.returncode != 0 or not out_path.exists():
            tail = (done.stdout + done.stderr)[-3000:]
            raise RuntimeError(f"blender exited with {done.returncode}:\n{tail}")
        return json.loads(out_path.read_text())


def importer_vertex_order(indices_per_primitive: list) -> list:
    """The glTF vertices Blender's importer keeps, in its order: per primitive, the sorted unique indices.

    Args:
        indices_per_primitive: one ``(M,)`` integer array per primitive of the mesh.

    Returns:
        one ``(N_p,)`` int64 array per primitive (indices into that primitive's vertices).
    """
    return [np.unique(np.asarray(indices, dtype=np.int64)) for indices in indices_per_primitive]


# ================================================================================================ the Blender side


def blender_main(argv: list[str]) -> None:
    """Entry point inside Blender: ``argv = [job.json, out.json]``."""
    np.bool = bool  # Blender 3.4's glTF importer still uses the alias numpy 1.24 removed
    import bpy

    job = json.loads(Path(argv[0]).read_text())
    results = [import_and_evaluate(spec) for spec in job["imports"]]
    Path(argv[1]).write_text(json.dumps({"blender": bpy.app.version_string, "imports": results}))


def import_and_evaluate(spec: dict[str, Any]) -> dict[str, Any]:
    """Import ``spec["path"]`` into an empty scene at ``spec["fps"]`` and evaluate it at ``spec["frames"]``."""
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = int(spec.get("fps", 24))
    scene.render.fps_base = 1.0
    bpy.ops.import_scene.gltf(filepath=spec["path"])
    meshes = [o for o in scene.objects if o.type == "MESH"]
    if spec.get("preserve_volume") is not None:
        for obj in meshes:
            for modifier in obj.modifiers:
                if modifier.type == "ARMATURE":
                    modifier.use_deform_preserve_volume = bool(spec["preserve_volume"])
    results = [describe_mesh(obj) for obj in meshes]
    for result in results:
        result["frames"] = []
    for frame in spec.get("frames", []):
        whole = math.floor(frame)
        scene.frame_set(whole, subframe=frame - whole)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for obj, result in zip(meshes, results):
            result["frames"].append(evaluated_world_positions(obj, depsgraph))
    return {
        "path": spec["path"],
        "scene_fps": scene.render.fps,
        "frame_start": scene.frame_start,
        "frame_end": scene.frame_end,
        "actions": [action.name for action in bpy.data.actions],
        "meshes": results,
    }


def describe_mesh(obj) -> dict[str, Any]:
    """Name, rest vertices (glTF axes, object space as imported), shape keys, their action, modifiers."""
    mesh = obj.data
    rest = np.empty(3 * len(mesh.vertices))
    mesh.vertices.foreach_get("co", rest)
    keys = mesh.shape_keys
    action = keys.animation_data.action if keys is not None and keys.animation_data else None
    fcurves = list(action.fcurves) if action is not None else []
    return {
        "name": obj.name,
        "vertex_count": len(mesh.vertices),
        "rest": blender_to_gltf_axes(rest.reshape(-1, 3)).ravel().tolist(),
        "shape_keys": [block.name for block in keys.key_blocks] if keys is not None else [],
        "shape_key_action": action.name if action is not None else None,
        "shape_key_action_root": action.id_root if action is not None else None,
        "shape_key_fcurves": [curve.data_path for curve in fcurves],
        "shape_key_interpolations": sorted({k.interpolation for curve in fcurves for k in curve.keyframe_points}),
        "modifiers": [
            {
                "type": modifier.type,
                "object": modifier.object.name if getattr(modifier, "object", None) else None,
                "preserve_volume": getattr(modifier, "use_deform_preserve_volume", None),
            }
            for modifier in obj.modifiers
        ],
    }


def evaluated_world_positions(obj, depsgraph) -> list[float]:
    """The evaluated mesh's vertices in world space and glTF axes, flattened ``(N*3,)``."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        local = np.empty(3 * len(mesh.vertices))
        mesh.vertices.foreach_get("co", local)
        world = np.array(evaluated.matrix_world, dtype=np.float64)
        points = local.reshape(-1, 3) @ world[:3, :3].T + world[:3, 3]
    finally:
        evaluated.to_mesh_clear()
    return blender_to_gltf_axes(points).ravel().tolist()


def blender_to_gltf_axes(points):
    """Blender Z-up ``(x, y, z)`` -> glTF Y-up ``(x, z, -y)``: ``(N, 3)`` float64 in and out."""
    return np.stack([points[:, 0], points[:, 2], -points[:, 1]], axis=1)


if __name__ == "__main__":
    blender_main(sys.argv[sys.argv.index("--") + 1 :])
