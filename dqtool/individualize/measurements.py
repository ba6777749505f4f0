"""Measurement files (``schema: dqtool-measurements/1``): one patient's measured sizes, read strictly.

A measurement file is YAML (read with the safe loader only)::

    schema: dqtool-measurements/1   # required
    subject: P-0042                 # optional pseudonymous code (text); never a name, date, e-mail or phone number
    units: cm                       # optional: mm | cm | m | in, the unit of every value that names none; default mm
    profile: mixamo                 # optional: a built-in profile name or a path to a profile YAML; default: detected
    measurements:                   # required: measurement name -> value
      stature: 171.0                              # a bare number: every side the profile defines
      upper_arm_length: {left: 30.9, right: 31.3} # per side; either may be missing
      thigh_girth: {value: 55, units: cm}         # a value in its own unit
      forearm_length: {left: {value: 258, units: mm}, right: 25.9}
      hand_length: {left: 18.6, right: 18.9, units: cm}  # 'units' beside left/right applies to both

Every value is converted to millimetres. :func:`read_measurements` reports every problem of a file at once, one
line each as ``FILE:LINE: what is wrong``, in a :class:`MeasurementErrors`:

- YAML that is not UTF-8, not YAML, empty or not a mapping; duplicate keys (PyYAML would keep the last);
- tags other than YAML's plain ones (``!!python/object...``, ``!!binary``, any ``!custom`` tag): refused unbuilt;
- a missing ``schema``, or another version (then that is the only problem reported: the file follows other rules);
- unknown keys and measurement names, with the nearest valid one; a side the profile does not define;
- values that are not positive finite numbers (booleans, quoted numbers, ``.nan``, ``.inf``, 0, negatives);
- unknown units; probable unit slips (far outside the reference range in its unit, inside it in another);
- identifying keys anywhere (``name``, ``date_of_birth``, ``email``, ``mrn`` ... in any case, with ``-``, ``_``,
  space or nothing between the words); a ``subject`` that looks like an e-mail address, a date or a phone number;
- values far outside the adult reference range (see :mod:`.reference`): below ``FAR_BELOW`` (0.6) times its low
  end or above ``FAR_ABOVE`` (1.6) times its high end, unless ``allow_outside_reference`` gives the reason. Values
  merely outside the range, or far outside when allowed, become warnings in :attr:`MeasurementFile.warnings`.

No message echoes the value of an identifying key or subject.

This module is the entry point (reading, peeking); the parts live beside it: :mod:`.measurement_model` (names,
units, the types), :mod:`.yaml_nodes` (bytes to YAML nodes), :mod:`.measurement_reader` (the content's checks),
:mod:`.measured_values` (one value's checks), :mod:`.privacy` (identifying data), :mod:`.measurement_writer`.
"""

from __future__ import annotations

import hashlib
import os

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode

from . import plausibility
from .measurement_model import (
    SCHEMA,
    STANDARD_NAMES,
    STANDARD_SIDES,
    UNITS,
    UNSIDED_STANDARD_NAMES,
    MeasurementErrors,
    MeasurementFile,
    Target,
)
from .measurement_reader import MeasurementReader
from .measurement_writer import dump_measurements
from .plausibility import Given
from .privacy import is_identifying
from .yaml_depth import too_deep
from .yaml_nodes import compose_document, decode_text, is_text, read_bytes

__all__ = [  # what callers import from here: the files' names and units, their types, reading and writing them
    "SCHEMA",
    "STANDARD_NAMES",
    "STANDARD_SIDES",
    "UNITS",
    "UNSIDED_STANDARD_NAMES",
    "MeasurementErrors",
    "MeasurementFile",
    "Target",
    "dump_measurements",
    "is_identifying",
    "parse_measurements",
    "peek_measurement_names",
    "peek_profile",
    "read_measurements",
]


def read_measurements(
    path, known: dict[str, frozenset[str]] | None = None, allow_outside_reference: str | None = None
) -> MeasurementFile:
    """Read and check a measurement file.

    Args:
        path: the YAML file.
        known: the measurement names the chosen profile defines -> the sides it defines for each (``{"both"}`` for an
            unsided one). None: :data:`STANDARD_SIDES`.
        allow_outside_reference: the reason values far outside the adult reference ranges are right (a child, a
            limb difference...): they become warnings that name it instead of errors.

    Returns:
        The file's targets, one per side: a bare number gives one target per side the profile defines.

    Raises:
        MeasurementErrors: every problem found, one line each.
    """
    path = os.fspath(path)
    data = read_bytes(path)
    text = decode_text(data, path)
    return _parse(text, path, hashlib.sha256(data).hexdigest(), known, allow_outside_reference)


def parse_measurements(
    text: str,
    path: str = "<string>",
    known: dict[str, frozenset[str]] | None = None,
    allow_outside_reference: str | None = None,
) -> MeasurementFile:
    """:func:`read_measurements` on a string (``sha256`` is that of its UTF-8 bytes)."""
    return _parse(text, path, hashlib.sha256(text.encode("utf-8")).hexdigest(), known, allow_outside_reference)


def peek_profile(path) -> str | None:
    """The ``profile`` a measurement file names, without checking the rest (to choose ``known`` for
    :func:`read_measurements`); None when it names none or cannot be read (the full read reports why)."""
    value = _peek(path, "profile")
    return value.value if value is not None and is_text(value) and value.value.strip() else None


def peek_measurement_names(path) -> list[str]:
    """The measurement names a file gives, without checking them (so a caller can report what else is wrong
    with them, such as joints the template lacks, beside the file's own problems); [] when unreadable."""
    value = _peek(path, "measurements")
    if not isinstance(value, MappingNode):
        return []
    return [key.value for key, _ in value.value if isinstance(key, ScalarNode)]


def _peek(path, top_level_key: str) -> Node | None:
    try:
        text = decode_text(read_bytes(os.fspath(path)), os.fspath(path))
        root = None if too_deep(text) else yaml.compose(text, Loader=yaml.SafeLoader)
    except (MeasurementErrors, yaml.YAMLError, RecursionError):
        return None
    if not isinstance(root, MappingNode):
        return None
    return next(
        (value for key, value in root.value if isinstance(key, ScalarNode) and key.value == top_level_key), None
    )


def _parse(text: str, path: str, sha256: str, known, allow_outside_reference) -> MeasurementFile:
    root = compose_document(text, path)
    reader = MeasurementReader(path, STANDARD_SIDES if known is None else known, allow_outside_reference)
    result = reader.read(root)
    if reader.problems:
        raise MeasurementErrors(reader.sorted_problems(), path, reader.warnings)
    subject, units, profile, targets, suppress = result
    given = {(t.name, t.side): Given(t.value_mm, f"line {t.line}", f"{path}:{t.line}") for t in targets}
    warnings, suppressions = plausibility.checked(given, suppress)
    return MeasurementFile(path, sha256, subject, units, profile, targets, reader.warnings + warnings, suppressions)
