"""dqtool.discovery lists the same entry points as importlib.metadata (the oracle), in the same order."""

from __future__ import annotations

import sys
import zipfile
from importlib import metadata

import pytest

from dqtool import discovery


def fast_path_expected() -> bool:
    """Whether discovery may read the folders itself: no finder on ``sys.meta_path`` lists distributions of its
    own.  A library imported by an earlier test can install one (distributed brings the importlib_metadata
    backport, which also takes that job from the standard finder); discovery then leaves the work to
    importlib.metadata, as it should, and the results must still agree."""
    return not any(discovery._reports_distributions(f) for f in sys.meta_path)


def test_a_finder_that_lists_distributions_of_its_own_is_left_to_importlib_metadata(monkeypatch):
    class Listing:
        def find_spec(self, *args):
            return None

        def find_distributions(self, *args, **kwargs):
            return iter(())

    monkeypatch.setattr(sys, "meta_path", [*sys.meta_path, Listing()])
    found = discovery.entry_points("dqtool")
    assert found and not any(isinstance(ep, discovery.EntryPoint) for ep in found)
    assert listed(found) == listed(metadata.entry_points(group="dqtool"))


def listed(entry_points) -> list[tuple]:
    return [(ep.name, ep.value, ep.group, ep.dist.name, ep.dist.version) for ep in entry_points]


@pytest.mark.parametrize("group", ["dqtool", "console_scripts"])
def test_installed_entry_points_match_importlib_metadata(group):
    found = discovery.entry_points(group)
    assert found
    assert all(isinstance(ep, discovery.EntryPoint) for ep in found) == fast_path_expected()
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
    assert all(isinstance(ep, discovery.EntryPoint) for ep in found) == fast_path_expected()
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
