"""Rig checks and repairs.

- :mod:`dqtool.rig.rules`: the rule contract (:class:`Rule`, :class:`Finding`, :class:`Severity`), the
  :class:`ValidationContext` a rule's ``check`` receives, and the built-in rules DQ001... (method.md section 4),
  one module per rule family.
- :mod:`dqtool.rig.validate`: ``validate(asset, ...) -> Report``; :mod:`dqtool.rig.report_formats` renders it.
- :mod:`dqtool.rig.reorder`: ``reorder(asset, order)``, joint lists into depth (or parents-first) order.
- :mod:`dqtool.rig.align`: ``align(asset, axis)``, joint frames re-oriented so the limb axis runs to the child.
"""

from __future__ import annotations

from .rules import AXES, Finding, Rule, Severity, ValidationContext

__all__ = ["AXES", "Finding", "Rule", "Severity", "ValidationContext"]
