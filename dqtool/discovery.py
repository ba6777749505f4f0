"""Finding the installed plugins' entry points without importing :mod:`importlib.metadata`.

Importing :mod:`importlib.metadata` costs a short command 50-80 ms (it brings ``email``, ``zipfile``, ``csv`` and
more), several times what reading the few ``entry_points.txt`` files takes.  :func:`entry_points` reads them
the way :mod:`importlib.metadata` does for the common layout, every ``sys.path`` entry a plain folder of
``*.dist-info`` and ``*.egg-info`` folders: in ``sys.path`` order, the first distribution of a (normalised) name
winning, each file's entry points in file order.  Anything else -- a zip file or an ``.egg`` on the path, a
finder on ``sys.meta_path`` that reports its own distributions -- goes to :mod:`importlib.metadata` itself.
"""

from __future__ import annotations

import functools
import importlib
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

_INFO_SUFFIXES = (".dist-info", ".egg-info")
_VALUE = re.compile(r"(?P<module>[\w.]+)\s*(:\s*(?P<attr>[\w.]+)\s*)?((?P<extras>\[.*\])\s*)?$")


class _Unusual(Exception):
    """A layout the fast path does not read: ask :mod:`importlib.metadata`."""


@dataclass(frozen=True)
class Distribution:
    """An installed distribution's name and version, read from its metadata headers when first asked for."""

    folder: Path

    @functools.cached_property
    def _headers(self) -> dict[str, str]:
        headers: dict[str, str] = {}
        for file_name in ("METADATA", "PKG-INFO"):
            try:
                text = (self.folder / file_name).read_text(encoding="utf-8")
            except OSError:
                continue
            for line in text.splitlines():
                if not line.strip():
                    break  # the headers end at the first empty line
                key, colon, value = line.partition(":")
                if colon and not line[0].isspace():
                    headers.setdefault(key.strip().lower(), value.strip())
            break
        return headers

    @property
    def name(self) -> str | None:
        return self._headers.get("name")

    @property
    def version(self) -> str | None:
        return self._headers.get("version")


@dataclass(frozen=True)
class EntryPoint:
    """One entry point (``name = module:attribute``) of a distribution."""

    name: str
    value: str
    group: str
    dist: Distribution | None

    def load(self):
        """The object the entry point names, its module imported."""
        match = _VALUE.match(self.value)
        if match is None:
            raise ValueError(f"entry point {self.name!r}: cannot parse {self.value!r}")
        target = importlib.import_module(match.group("module"))
        for attribute in filter(None, (match.group("attr") or "").split(".")):
            target = getattr(target, attribute)
        return target


def entry_points(group: str) -> list:
    """The entry points of ``group`` of every installed distribution, as :mod:`importlib.metadata` lists them."""
    try:
        return _fast_entry_points(group)
    except _Unusual:
        from importlib import metadata

        return list(metadata.entry_points(group=group))


def _fast_entry_points(group: str) -> list[EntryPoint]:
    """Raises :class:`_Unusual` for a layout it does not read."""
    if any(_reports_distributions(finder) for finder in sys.meta_path):
        raise _Unusual
    found: list[EntryPoint] = []
    seen: set[str] = set()
    for entry in sys.path:
        for folder in _info_folders(entry):
            name = _normalised(folder.name.rpartition(".")[0].partition("-")[0])
            if name in seen:
                continue
            seen.add(name)
            found += _read_entry_points(folder, group)
    return found


def _reports_distributions(finder) -> bool:
    """Whether a ``sys.meta_path`` finder lists distributions of its own (the standard path finder aside)."""
    from importlib.machinery import PathFinder

    return finder is not PathFinder and callable(getattr(finder, "find_distributions", None))


def _info_folders(entry: str) -> list[Path]:
    """The ``*.dist-info`` and ``*.egg-info`` folders of one ``sys.path`` entry, in listing order."""
    root = entry or "."
    if os.path.isfile(root) or os.path.basename(root).lower().endswith(".egg"):
        raise _Unusual  # a zip file or an egg on the path
    try:
        children = os.listdir(root)
    except OSError:
        return []  # not a folder (a path hook's name, a folder that does not exist): nothing installed there
    return [Path(root, child) for child in children if child.lower().endswith(_INFO_SUFFIXES)]


def _normalised(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower().replace("-", "_")


def _read_entry_points(folder: Path, group: str) -> list[EntryPoint]:
    """The entry points of ``group`` in ``folder/entry_points.txt`` (an ini file: ``[group]``, ``name = value``)."""
    try:
        text = (folder / "entry_points.txt").read_text(encoding="utf-8")
    except OSError:
        return []
    found, section, dist = [], None, Distribution(folder)
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line.strip("[]")
        elif section == group:
            name, _, value = line.partition("=")
            found.append(EntryPoint(name.strip(), value.strip(), group, dist))
    return found
