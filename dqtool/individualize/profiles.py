"""Profiles: what each measurement name means on one family of rigs (``schema: dqtool-profile/1``).

A profile maps measurement names to a template's geometry, one definition per name:

- ``kind: length`` with ``from``/``to`` joints: the rest-pose world distance between the two joint centres;
- ``kind: girth`` with a bone (``from``/``to`` joints) and ``at`` (fraction along it from ``from``): the perimeter
  of the convex hull of the rest-pose mesh's cross-section loops that enclose the bone's point, in the plane
  perpendicular to the bone there;
- ``kind: height``: the rest-pose mesh's extent along the world up axis;
- ``kind: extent`` with a bone (``from``/``to``): the extent, along the bone, of the rest-pose vertices whose
  top-weighted joint is ``from`` or below it; with ``horizontal: true`` along the bone's direction on the floor
  (a foot's heel-to-toe length, which no pair of joint centres gives).

A definition is either unsided (``from``/``to``/``at`` at its top level) or has ``left`` and/or ``right`` variants
(a template of one limb defines only its side).
Joint names match a node's name exactly, after its namespace (``mixamorig:Hips`` matches ``Hips``) or after one of
the profile's ``joint_prefixes`` (``mixamorig_Hips``).

Built-in profiles live in ``profiles/*.yaml`` beside this module; :func:`load_profile` takes a built-in name or a
path, :func:`detect_profile` picks the built-in whose joints an asset has.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from ..errors import InputError, InputErrors
from ..model import Asset
from .kinds import REGISTRY, kind_names
from .yaml_depth import MAX_DEPTH, too_deep

SCHEMA = "dqtool-profile/1"
SIDES = ("left", "right")
BUILTIN_FOLDER = Path(__file__).with_name("profiles")


@dataclass(frozen=True)
class Site:
    """One side of a measurement definition.

    Attributes:
        side: ``left``, ``right`` or ``both`` (an unsided definition).
        start, end: the ``from``/``to`` joint names (None for a height).
        at: for a girth, the fraction along the bone from ``start``.
        horizontal: for an extent, measure along the bone's direction projected on the floor.
    """

    side: str
    start: str | None = None
    end: str | None = None
    at: float | None = None
    horizontal: bool = False

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(j for j in (self.start, self.end) if j is not None)


@dataclass(frozen=True)
class Definition:
    """A measurement name's meaning in a profile: its kind and one site per side."""

    name: str
    kind: str
    sites: tuple[Site, ...]

    @property
    def sides(self) -> frozenset[str]:
        return frozenset(s.side for s in self.sites)

    def site(self, side: str) -> Site:
        return next(s for s in self.sites if s.side == side)


@dataclass
class Profile:
    """A loaded profile.

    Attributes:
        name: its name (a built-in's file stem, or the ``name`` key).
        description: one line for ``dqtool profiles``.
        up: the world up axis of the rigs it describes (``+y`` or ``+z``); None: the asset's own.
        joint_prefixes: name prefixes a rig's joints may carry besides a ``namespace:`` (``mixamorig_``).
        definitions: measurement name -> definition, in file order.
        source: ``built-in`` or the path it was read from.
        text: the YAML text it was read from (``dqtool profiles show`` prints it).
    """

    name: str
    description: str
    definitions: dict[str, Definition]
    up: str | None = None
    joint_prefixes: tuple[str, ...] = ()
    source: str = "built-in"
    text: str = ""

    def known_sides(self) -> dict[str, frozenset[str]]:
        """Measurement name -> the sides it defines (what a measurement file may give)."""
        return {name: d.sides for name, d in self.definitions.items()}

    def all_joints(self) -> list[str]:
        names = {j for d in self.definitions.values() for s in d.sites for j in s.joints}
        return sorted(names)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in BUILTIN_FOLDER.glob("*.yaml"))


def load_profile(name_or_path: str | Path, relative_to: str | Path | None = None) -> Profile:
    """A built-in profile by name, or a profile YAML file by path (relative to ``relative_to``'s folder when given
    and the path is not absolute).

    Raises:
        InputError: no such profile, or the file breaks the schema (every problem, one line each).
    """
    text_name = str(name_or_path)
    if text_name in builtin_names():
        path = BUILTIN_FOLDER / f"{text_name}.yaml"
        return parse_profile(path.read_text(encoding="utf-8"), str(path), source="built-in")
    path = Path(name_or_path)
    if relative_to is not None and not path.is_absolute():
        path = Path(relative_to).parent / path
    if not _is_file(path):
        close = difflib.get_close_matches(text_name, builtin_names(), n=1)
        hint = f"; did you mean {close[0]}?" if close else f" (built-in: {', '.join(builtin_names())})"
        shown = text_name if len(text_name) <= 80 else text_name[:77] + "..."
        raise InputError(
            f"profile {shown!r} is neither a built-in profile nor a file{hint}",
            None if relative_to is None else str(relative_to),
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InputError(f"cannot read the profile: {error}", str(path)) from error
    return parse_profile(text, str(path), source=str(path))


def _is_file(path: Path) -> bool:
    """Whether ``path`` is a regular file; False for a name the system cannot even look up (too long, NUL)."""
    try:
        return path.is_file()
    except (OSError, ValueError):
        return False


def parse_profile(text: str, path: str, source: str = "built-in") -> Profile:
    """Parse a profile's YAML text (safe loader).

    Raises:
        InputError: not YAML, wrong schema, or malformed definitions (all problems in one message, one per line).
    """
    if too_deep(text):
        raise InputError(f"not a valid profile YAML file: nested deeper than {MAX_DEPTH} levels", path)
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise InputError(f"not a valid profile YAML file: {str(error).splitlines()[0]}", path) from None
    except RecursionError:
        raise InputError("not a valid profile YAML file: nested too deeply", path) from None
    problems: list[str] = []
    if not isinstance(document, dict):
        raise InputError("a profile is a YAML mapping with 'schema', 'name' and 'measurements'", path)
    if document.get("schema") != SCHEMA:
        problems.append(f"schema {document.get('schema')!r} is not supported (this dqtool reads {SCHEMA})")
    raw = document.get("measurements")
    if not isinstance(raw, dict) or not raw:
        problems.append("'measurements' must be a mapping of measurement names to definitions")
        raw = {}
    definitions = {}
    for name, spec in raw.items():
        definition = _definition(str(name), spec, problems)
        if definition is not None:
            definitions[str(name)] = definition
    up = document.get("up")
    if up is not None and up not in ("+y", "+z"):
        problems.append(f"up must be +y or +z, not {up!r}")
    prefixes = document.get("joint_prefixes", [])
    if not isinstance(prefixes, list) or not all(isinstance(x, str) for x in prefixes):
        problems.append("joint_prefixes must be a list of strings")
        prefixes = []
    if problems:
        raise InputErrors([f"{path}: {p}" for p in problems])
    name = str(document.get("name") or Path(path).stem)
    return Profile(
        name=name,
        description=str(document.get("description", "")),
        definitions=definitions,
        up=up,
        joint_prefixes=tuple(prefixes),
        source=source,
        text=text,
    )


def _definition(name: str, spec: Any, problems: list[str]) -> Definition | None:
    kind = REGISTRY.get(spec.get("kind")) if isinstance(spec, dict) and isinstance(spec.get("kind"), str) else None
    if kind is None:
        problems.append(f"measurement {name!r}: needs 'kind' (one of {', '.join(kind_names())})")
        return None
    if not kind.sided:
        return Definition(name, kind.name, (Site("both"),))
    sided = {side: spec[side] for side in SIDES if side in spec}
    for side, part in sided.items():
        if not isinstance(part, dict):
            problems.append(f"measurement {name!r} ({side}): a mapping of 'from', 'to' (and 'at') is needed")
            return None
    parts = [(side, {**spec, **part}) for side, part in sided.items()] if sided else [("both", spec)]
    sites = [
        kind.parse_site(f"measurement {name!r}" + ("" if side == "both" else f" ({side})"), side, part, problems)
        for side, part in parts
    ]
    if any(s is None for s in sites):
        return None
    return Definition(name, kind.name, tuple(sites))


# --- joint names in an asset ----------------------------------------------------------------------------------------


def bare_name(node_name: str, prefixes: tuple[str, ...] = ()) -> str:
    """A node name without its namespace (``mixamorig:Hips`` -> ``Hips``) or one of ``prefixes``
    (``mixamorig_Hips`` -> ``Hips`` with the prefix ``mixamorig_``)."""
    name = node_name.rsplit(":", 1)[-1]
    for prefix in prefixes:
        if prefix and name.startswith(prefix) and len(name) > len(prefix):
            return name[len(prefix) :]
    return name


def joint_lookup(asset: Asset, prefixes: tuple[str, ...] = ()) -> dict[str, int]:
    """Profile joint name -> node index: every node's exact name, and its bare name (:func:`bare_name`) where
    that is unambiguous.  Skin joints win over other nodes of the same name."""
    joints = {int(n) for skin in asset.skins for n in skin.joints}
    order = sorted(range(len(asset.nodes)), key=lambda n: (n not in joints, n))
    bare = {n: bare_name(asset.nodes.names[n], prefixes) for n in order}
    counts: dict[str, int] = {}
    for name in bare.values():
        counts[name] = counts.get(name, 0) + 1
    lookup: dict[str, int] = {}
    for n in order:
        lookup.setdefault(asset.nodes.names[n], n)
    for n in order:
        if counts[bare[n]] == 1 or n in joints:
            lookup.setdefault(bare[n], n)
    return lookup


def profile_lookup(profile: Profile, asset: Asset) -> dict[str, int]:
    return joint_lookup(asset, profile.joint_prefixes)


def close_joint_names(name: str, asset: Asset, prefixes: tuple[str, ...] = ()) -> list[str]:
    names = sorted({bare_name(n, prefixes) for n in asset.nodes.names if n})
    return difflib.get_close_matches(bare_name(name, prefixes), names, n=3, cutoff=0.5)


def detect_profile(asset: Asset) -> tuple[Profile, float]:
    """The built-in profile with the largest share of its joints present in ``asset`` (ties: the one with more
    joints, then by name), and that share.

    Raises:
        InputError: no built-in profile has even half of its joints in the asset.
    """
    scored = []
    for name in builtin_names():
        profile = load_profile(name)
        lookup = profile_lookup(profile, asset)
        joints = profile.all_joints()
        share = sum(j in lookup for j in joints) / len(joints) if joints else 0.0
        scored.append((share, len(joints), name, profile))
    share, _, _, best = max(scored, key=lambda s: (s[0], s[1], [-ord(c) for c in s[2]]))
    if share < 0.5:
        raise InputError(
            f"no built-in profile fits this rig's joint names (best: {best.name}, "
            f"{share:.0%} of its joints); pass --profile or 'profile:' with a profile YAML file",
            asset.source_path,
        )
    return best, share
