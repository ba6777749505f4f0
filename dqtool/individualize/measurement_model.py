"""What a measurement file holds once read: its schema's names and units, the measured values (:class:`Target`),
the whole file (:class:`MeasurementFile`) and the error that lists every problem of one (:class:`MeasurementErrors`).

The other measurement modules build on these; :mod:`.measurements` reads files into them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputErrors

UNITS: dict[str, float] = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}  # millimetres per unit
STANDARD_NAMES: tuple[str, ...] = (
    "stature",
    "upper_arm_length",
    "forearm_length",
    "hand_length",
    "thigh_length",
    "shank_length",
    "foot_length",
    "upper_arm_girth",
    "forearm_girth",
    "wrist_girth",
    "thigh_girth",
    "knee_girth",
    "calf_girth",
    "ankle_girth",
    "neck_girth",
)
UNSIDED_STANDARD_NAMES = frozenset({"stature", "neck_girth"})
STANDARD_SIDES: dict[str, frozenset[str]] = {
    name: frozenset({"both"}) if name in UNSIDED_STANDARD_NAMES else frozenset({"left", "right"})
    for name in STANDARD_NAMES
}
SCHEMA = "dqtool-measurements/1"
TOP_LEVEL_KEYS = ("schema", "subject", "units", "profile", "measurements", "suppress")
VALUE_KEYS = ("left", "right", "value", "units")
MAX_FILE_BYTES = 1 << 20


@dataclass(frozen=True)
class Target:
    """One measured value: a measurement name, the side it is for, its value in millimetres, its YAML line."""

    name: str
    side: str  # "left" | "right" | "both"
    value_mm: float
    line: int | None = None  # 1-based line in the YAML file


@dataclass
class MeasurementFile:
    """A measurement file that passed every check (warnings aside)."""

    path: str
    sha256: str  # of the file's bytes
    subject: str | None
    units: str  # the file's default unit
    profile: str | None  # as written (a built-in name or a path); None: detect
    targets: list[Target]
    warnings: list[str] = field(default_factory=list)  # one line each, "FILE:LINE: ..."
    suppressions: list[dict] = field(default_factory=list)  # plausibility checks suppressed: check, reason, ...
    row: int | None = None  # a cohort's row (its line in a YAML list)


class MeasurementErrors(InputErrors):
    """Every problem of a measurement file, one line each (``FILE:LINE: what is wrong``), and the warnings found
    on the way."""

    def __init__(self, problems: list[str], path: str | None = None, warnings: list[str] | None = None):
        super().__init__(problems, path)
        self.warnings = list(warnings or [])
