"""``--upload``'s two sides without a cluster (:mod:`dqtool.batch.upload`): the client's bundles and the worker's
run in a temporary folder, here in one process.  tests/test_dask.py runs them on a real cluster."""

from __future__ import annotations

from pathlib import Path

from dqtool.batch import FileJob
from dqtool.batch.upload import UploadedJob, Uploading, bundle_of
from dqtool.cli.bake import bake_into
from fixtures.rigs import bent_cylinder

SETTINGS = dict(
    method="dqs-bc",
    method_options={},
    fps=None,
    animation_key=None,
    mode="full",
    interpolation="step",
    sparse=True,
    quantize=False,
    batch_frames=None,
)


class Here:
    """An executor running every item in this process (what a Dask worker does with it)."""

    def map_as_completed(self, function, items):
        for index in range(len(items)):
            yield index, function(items[index])


def test_a_file_baked_through_a_bundle_is_the_local_bake_and_its_lines_name_the_client_paths(tmp_path):
    from dqtool.io import files

    source = tmp_path / "in" / "rig.glb"
    source.parent.mkdir()
    files.save(bent_cylinder(rings=8, segments=8, frames=11), source)
    local = bake_into(str(source), str(tmp_path / "local" / "rig.glb"), **SETTINGS)
    items = [
        (str(source), {"output": str(tmp_path / "out" / "rig.glb")}),
        (str(tmp_path / "gone.glb"), {"output": "x.glb"}),
    ]
    results = dict(Uploading(Here()).map_as_completed(FileJob(bake_into, SETTINGS), items))
    assert (tmp_path / "out" / "rig.glb").read_bytes() == (tmp_path / "local" / "rig.glb").read_bytes()
    assert results[0].line.split(", ")[:3] == local.line.replace("local", "out").split(", ")[:3]
    assert results[0].data["output"] == [str(tmp_path / "out" / "rig.glb")] and "dqtool-upload" not in results[0].line
    assert results[1].exit_code == 2 and results[1].line == f"{tmp_path / 'gone.glb'}: no such file"
    assert not Path("x.glb").exists()


def test_a_usd_layer_that_names_other_files_is_refused_in_one_line(tmp_path):
    shot = tmp_path / "shot.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@base.usda@, @more.usda@]\n)\n")
    bundle = bundle_of(str(shot), str(tmp_path / "out" / "shot.usda"))
    assert list(bundle.files) == ["shot.usda"], "a layer is sent alone"
    result = UploadedJob(FileJob(bake_into, SETTINGS))((bundle, {})).result
    assert result.exit_code == 2 and "\n" not in result.line
    assert result.line.startswith(f"{shot}: refers to 'base.usda' and 1 more: --upload sends only USD layers")
    assert not (tmp_path / "out").exists()


def test_upload_without_a_scheduler_and_a_config_file_it_cannot_send_are_refused_in_one_line(tmp_path, run_cli):
    from dqtool.io import files

    source = tmp_path / "rig.glb"
    files.save(bent_cylinder(rings=8, segments=8, frames=11), source)
    for command in (["validate", source], ["bake", source, "-o", tmp_path / "out.glb"]):
        code, _, err = run_cli(*command, "--upload")
        assert code == 2 and err.strip().endswith("give --scheduler ADDRESS too") and err.count("\n") == 1
    (tmp_path / "dqtool.toml").write_text("[validate]\n")
    code, _, err = run_cli(
        "validate", source, "--config", tmp_path / "dqtool.toml", "--upload", "--scheduler", "tcp://127.0.0.1:1"
    )
    assert code == 2 and "--config names a file on this machine" in err and err.count("\n") == 1
    assert not (tmp_path / "out.glb").exists()
