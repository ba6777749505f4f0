"""dqtool.discovery lists the same entry points as importlib.metadata (the oracle), in the same order."""

from __future__ import annotations

import sys
import zipfile
from importlib import metadata

import pytest

from dqtool import discovery


def listed(entry_points) -> list[tuple]:
    return [(ep.name, ep.value, ep.group, ep.dist.name, ep.dist.version) for ep in entry_points]


@pytest.mark.parametrize("group", ["dqtool", "console_scripts"])
def test_installed_entry_points_match_importlib_metadata(group):
    found = discovery.entry_points(group)
    assert found and all(isinstance(ep, discovery.EntryPoint) for ep in found)  # the fast path read them
    assert listed(found) == listed(metadata.entry_points(group=group))


def write_dist(folder, stem, name, version, entry_points):
    info = folder / stem
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n\nName: not-this\n")
    (info / "entry_points.txt").write_text(entry_points)


def test_first_distribution_of_a_name_wins_and_sections_are_read_as_importlib_does(tmp_path, monkeypatch):
    first, second = tmp_path / "first", tmp_path / "second"
    write_dist(first, "My_Plugin-1.0.dist-info", "My_Plugin", "1.0", "[dqtool]\n# a comment\nalpha = os.path:join\n")
    write_dist(second, "my.plugin-2.0.dist-info", "my.plugin", "2.0", "[dqtool]\nshadowed = os\n")
    write_dist(second, "other-3.0.egg-info", "other", "3.0", "[other]\nx = os\n\n[ dqtool ]\n[dqtool]\nbeta=json\n")
    monkeypatch.setattr(sys, "path", [str(first), str(second), str(tmp_path / "missing")])
    found = discovery.entry_points("dqtool")
    assert all(isinstance(ep, discovery.EntryPoint) for ep in found)
    assert listed(found) == listed(metadata.entry_points(group="dqtool"))
    assert [ep.name for ep in found] == ["alpha", "beta"]
    import os.path

    assert found[0].load() is os.path.join


def test_a_zip_on_the_path_is_left_to_importlib_metadata(tmp_path, monkeypatch):
    archive = tmp_path / "plugins.zip"
    with zipfile.ZipFile(archive, "w") as zipped:
        zipped.writestr("zipped-1.0.dist-info/METADATA", "Name: zipped\nVersion: 1.0\n")
        zipped.writestr("zipped-1.0.dist-info/entry_points.txt", "[dqtool]\nzipped = json\n")
    monkeypatch.setattr(sys, "path", [str(archive)])
    found = discovery.entry_points("dqtool")
    assert [(ep.name, ep.dist.name) for ep in found] == [("zipped", "zipped")]
    assert not isinstance(found[0], discovery.EntryPoint)
