"""The rules of ``dqtool validate``, one module per rule family.

- :mod:`.core`: the rule contract (:class:`Rule`, :class:`Finding`, :class:`Severity`) and the
  :class:`ValidationContext` a rule's ``check`` receives; re-exported here, so plugins import them from
  ``dqtool.rig.rules``.
- one module per family (:mod:`.order`, :mod:`.limbs`, :mod:`.weights`, :mod:`.bones`, :mod:`.animation`,
  :mod:`.skins`, ...): each rule's check, its :class:`Rule` (code, name, severity, rationale, example, fix) beside
  it, and the family's ``RULES`` tuple.  A module of this package that defines ``RULES`` is a family: adding a
  family is adding a module.
- :mod:`.docs`: the rule table and sections of ``docs/validate.md``, generated from the rules
  (``python -m dqtool.rig.rules --docs``).

:func:`all_rules` gathers the built-in rules; the registry ``validate`` runs is :func:`registered_rules` (the
built-ins, registered by ``dqtool.default_plugins.rules``, plus every plugin's, through the ``register_rules``
hook).
"""

from __future__ import annotations

import importlib
import pkgutil
from types import ModuleType

from .core import (
    AXES,
    DEFAULT_TOLERANCE_DEG,
    LOCATION_FIELDS,
    MIN_MEAN_LENGTH,
    ORDERS,
    Finding,
    Limbs,
    Rule,
    Severity,
    SkinnedPrimitive,
    ValidationContext,
    angle_degrees,
    axis_vector,
)

NOT_FAMILIES = frozenset({"core", "docs", "__main__"})

__all__ = [
    "AXES",
    "DEFAULT_TOLERANCE_DEG",
    "LOCATION_FIELDS",
    "MIN_MEAN_LENGTH",
    "ORDERS",
    "Finding",
    "Limbs",
    "Rule",
    "Severity",
    "SkinnedPrimitive",
    "ValidationContext",
    "all_rules",
    "angle_degrees",
    "axis_vector",
    "families",
    "registered_rules",
    "rule_family",
]


def families() -> dict[str, ModuleType]:
    """The family modules of this package by short name (``"order"``), each with its ``RULES`` tuple."""
    out = {}
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name in NOT_FAMILIES or info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(module, "RULES"):
            out[info.name] = module
    return out


def all_rules() -> tuple[Rule, ...]:
    """Every built-in rule of every family, in code order.

    Raises:
        ValueError: two families define the same code (a programming error, caught by the tests).
    """
    by_code: dict[str, Rule] = {}
    for name, module in families().items():
        for rule in module.RULES:
            if rule.code in by_code:
                raise ValueError(f"rule {rule.code} is defined twice (the second time in family {name!r})")
            by_code[rule.code] = rule
    return tuple(by_code[code] for code in sorted(by_code))


def rule_family(rule: Rule) -> str | None:
    """The short name of the family module that defines ``rule`` (None for a plugin's rule)."""
    for name, module in families().items():
        if any(r is rule for r in module.RULES):
            return name
    return None


def registered_rules() -> dict[str, Rule]:
    """The rules ``validate`` runs by default, by code: the built-ins plus every plugin's (``register_rules``)."""
    from ... import plugins

    return dict(sorted(plugins.rules().items()))
