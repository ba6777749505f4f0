"""Measurement kinds: what a profile's ``kind:`` means, one class per kind, in one registry.

A kind says how a measurement is read from a profile (:meth:`Kind.parse_site`), measured on a rig's rest pose
(:meth:`Kind.measure`), met by the fit (:attr:`Kind.solve`, one of :data:`SOLVES`), judged in the report
(:attr:`Kind.tolerance`) and described in the profile JSON Schema (:meth:`Kind.schema_rules`).  A new kind is one
module with a :class:`Kind` subclass decorated with :func:`register`; profiles, ``measure``, the fit, the report and
:func:`dqtool.individualize.kinds.schema.profile_schema` pick it up from :data:`REGISTRY`.

How the fit meets a kind (``solve``):

- ``segment``: scales the segments between its two joints by target / template (exact in one step: a length);
- ``segment-solved``: scales the same segments by a factor the re-measuring rounds solve for (an extent);
- ``radial``: sets a radial factor round its bone at ``at``, solved in the rounds (a girth);
- ``global``: sets the global factor ``k`` of every unmeasured segment, solved in the rounds (a stature).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from ..measure import RestGeometry
    from ..profiles import Site

SOLVES = ("segment", "segment-solved", "radial", "global")


class Kind:
    """One measurement kind.  Subclasses set the class attributes and override what differs.

    Attributes:
        name: the profile's ``kind:`` value.
        solve: how the fit meets it (:data:`SOLVES`).
        tolerance: ``(relative, absolute mm)``: met within the larger of the two.
        sided: whether its definitions name joints per side (a height names none).
        description: one sentence for the docs and the JSON Schema.
    """

    name: ClassVar[str]
    solve: ClassVar[str]
    tolerance: ClassVar[tuple[float, float]]
    sided: ClassVar[bool] = True
    description: ClassVar[str] = ""

    def parse_site(self, where: str, side: str, spec: dict[str, Any], problems: list[str]) -> Site | None:
        """One side of a definition from its profile mapping (``from``/``to`` joints), or None with a problem
        line appended."""
        from ..profiles import Site

        if not isinstance(spec.get("from"), str) or not isinstance(spec.get("to"), str):
            problems.append(f"{where}: a {self.name} needs 'from' and 'to' joint names")
            return None
        options = self.site_options(where, spec, problems)
        return None if options is None else Site(side, spec["from"], spec["to"], **options)

    def site_options(self, where: str, spec: dict[str, Any], problems: list[str]) -> dict[str, Any] | None:
        """The kind's own keys of a site as :class:`~dqtool.individualize.profiles.Site` fields (``at``,
        ``horizontal``), or None with a problem line appended."""
        return {}

    def measure(self, geometry: RestGeometry, site: Site) -> tuple[float, str]:
        """``(value_mm, note)`` of one side on a rig's rest-pose geometry."""
        raise NotImplementedError

    def tolerance_mm(self, target_mm: float) -> float:
        relative, absolute = self.tolerance
        return max(relative * target_mm, absolute)

    def schema_rules(self) -> list[dict[str, Any]]:
        """JSON Schema ``then`` clauses for a definition of this kind (joined under ``if kind == name``)."""
        rules: list[dict[str, Any]] = [
            {"anyOf": [{"required": ["from", "to"]}, {"required": ["left"]}, {"required": ["right"]}]}
        ]
        if "at" not in self.site_keys():
            rules.append(
                {
                    "not": {"required": ["at"]},
                    "properties": {s: {"not": {"required": ["at"]}} for s in ("left", "right")},
                }
            )
        return rules

    def site_keys(self) -> tuple[str, ...]:
        """The keys a site of this kind may have."""
        return tuple(self.site_key_schemas())

    def site_key_schemas(self) -> dict[str, Any]:
        """Site key -> its JSON Schema (the ``from``/``to`` joints; a subclass adds its own keys)."""
        return {"from": {"$ref": "#/$defs/joint"}, "to": {"$ref": "#/$defs/joint"}}


REGISTRY: dict[str, Kind] = {}


def register(cls: type[Kind]) -> type[Kind]:
    """Class decorator: add a kind to :data:`REGISTRY` (a name registered twice is an error)."""
    if cls.solve not in SOLVES:
        raise ValueError(f"kind {cls.name!r}: solve must be one of {', '.join(SOLVES)}, not {cls.solve!r}")
    if cls.name in REGISTRY and type(REGISTRY[cls.name]) is not cls:
        raise ValueError(f"kind {cls.name!r} is registered twice")
    REGISTRY[cls.name] = cls()
    return cls


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def kind_of(name: str) -> Kind:
    """The registered kind ``name``.

    Raises:
        KeyError: no such kind.
    """
    return REGISTRY[name]


def kind_names() -> tuple[str, ...]:
    return tuple(REGISTRY)


BUILT_IN = ("length", "girth", "height", "extent")
"""The built-in kinds, in the order profiles and the schema list them (each module registers its kind)."""
for _module in BUILT_IN:
    importlib.import_module(f"{__name__}.{_module}")
