"""Adult reference ranges for dqtool's standard measurements, derived from ANSUR II.

Source: the 2012 US Army Anthropometric Survey (ANSUR II, Natick Soldier Research, Development and Engineering
Center), public working databases (4,082 men, 1,986 women), unweighted percentiles. The derived numbers live in
``data/reference_ranges.yaml`` beside this module; ``tests/test_measurements.py`` recomputes them from the shared
``ansur2-percentiles.csv`` and checks they match. To regenerate the file (from the repository root)::

    python -m dqtool.individualize.reference ../shared/anthropometry/ansur2-percentiles.csv \
        > dqtool/individualize/data/reference_ranges.yaml

Each range runs from the women's 1st percentile (``low_mm``) to the men's 99th (``high_mm``); strictly, from the
smaller 1st percentile of the two sexes to the larger 99th, which for every variable used here is the women's and
the men's. A value outside the range gets a warning; a value below ``FAR_BELOW`` times the low end or above
``FAR_ABOVE`` times the high end is an error unless the user allows it (see ``dqtool.individualize.measurements``).

These are plausibility checks, not definitions. ANSUR II measures surface landmarks with a tape or an
anthropometer; a profile measures joint-centre distances and mesh girths on a rig. So:

- ``upper_arm_length`` is ANSUR's acromion-radiale length, ``forearm_length`` radiale-stylion, ``hand_length`` and
  ``foot_length`` wrist crease to fingertip and heel to toe tip; a joint-to-joint length on a rig is close to these
  for the long bones and shorter for the foot when a profile measures ankle to toe joint.
- ``thigh_length`` is trochanterion height minus mid-patella knee height and ``shank_length`` mid-patella knee
  height minus lateral malleolus height, subtracted percentile by percentile. The percentile of a difference is not
  the difference of the percentiles, so these two are approximations.
- The upper-arm and forearm girths are ANSUR's flexed circumferences; a relaxed arm measures somewhat less.
- ``knee_girth`` has no ANSUR II variable. Its percentiles are the calf girth's (at mid-patella an adult knee
  measures about what the calf does), and its range is deliberately wide: from the women's 1st-percentile calf
  girth to halfway between the men's 99th-percentile calf and thigh girths, the two girths either side of the knee.
"""

from __future__ import annotations

import csv
import io
import math
import sys
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

import numpy as np
import yaml

FAR_BELOW = 0.6  # below this times the low end: far outside the range (an error unless allowed)
FAR_ABOVE = 1.6  # above this times the high end: far outside the range
SEXES = ("male", "female")
PERCENTILES = ("p1", "p5", "p50", "p95", "p99")
Z_SCORES = {"p1": -2.326348, "p5": -1.644854, "p50": 0.0, "p95": 1.644854, "p99": 2.326348}
"""The standard normal quantile of each tabled percentile."""
SOURCE = (
    "ANSUR II, 2012 US Army Anthropometric Survey (Natick Soldier Research, Development and Engineering "
    "Center), public working databases: 4,082 men, 1,986 women; unweighted percentiles"
)

# standard measurement -> (ANSUR II variable, variable subtracted from it or None)
DERIVATIONS: dict[str, tuple[str, str | None]] = {
    "stature": ("stature", None),
    "upper_arm_length": ("acromionradialelength", None),
    "forearm_length": ("radialestylionlength", None),
    "hand_length": ("handlength", None),
    "thigh_length": ("trochanterionheight", "kneeheightmidpatella"),
    "shank_length": ("kneeheightmidpatella", "lateralmalleolusheight"),
    "foot_length": ("footlength", None),
    "upper_arm_girth": ("bicepscircumferenceflexed", None),
    "forearm_girth": ("forearmcircumferenceflexed", None),
    "wrist_girth": ("wristcircumference", None),
    "thigh_girth": ("thighcircumference", None),
    "knee_girth": ("calfcircumference", None),  # no ANSUR II knee girth: see the module docstring
    "calf_girth": ("calfcircumference", None),
    "ankle_girth": ("anklecircumference", None),
    "neck_girth": ("neckcircumference", None),
}


@dataclass(frozen=True)
class Range:
    """The adult reference range of one measurement, in millimetres, and where it comes from."""

    low_mm: float
    high_mm: float
    median_male_mm: float
    median_female_mm: float
    source: str
    percentiles: dict[str, dict[str, float]] = field(default_factory=dict)  # sex -> {"p1": mm, ...}

    def percentile(self, sex: str, value_mm: float) -> float:
        """The percentile (0-100) a value sits at among one sex of ANSUR II: interpolated between the tabled
        percentiles on the normal scale (linearly in z), extrapolated from the nearest two beyond p1 and p99."""
        table = self.percentiles[sex]
        values = np.array([table[p] for p in PERCENTILES])
        z = np.array([Z_SCORES[p] for p in PERCENTILES])
        if value_mm <= values[0] or value_mm >= values[-1]:
            ends = slice(0, 2) if value_mm <= values[0] else slice(-2, None)
            slope = (z[ends][1] - z[ends][0]) / (values[ends][1] - values[ends][0])
            score = z[ends][0] + slope * (value_mm - values[ends][0])
        else:
            score = float(np.interp(value_mm, values, z))
        return 50.0 * (1.0 + math.erf(score / math.sqrt(2.0)))

    def percentile_text(self, value_mm: float) -> str:
        """``women's percentile 0.8, men's < 0.1``: where a value sits for each sex."""
        parts = []
        for sex, label in (("female", "women's"), ("male", "men's")):
            if sex not in self.percentiles:
                continue
            percentile = self.percentile(sex, value_mm)
            shown = "< 0.1" if percentile < 0.1 else "> 99.9" if percentile > 99.9 else f"{percentile:.1f}"
            parts.append(f"{label} percentile {shown}")
        return ", ".join(parts)

    def contains(self, value_mm: float) -> bool:
        return self.low_mm <= value_mm <= self.high_mm

    def is_far_outside(self, value_mm: float) -> bool:
        return value_mm < FAR_BELOW * self.low_mm or value_mm > FAR_ABOVE * self.high_mm


# --- deriving the table from the ANSUR II percentiles (run when regenerating, and by the tests) ----------------------


def read_ansur_percentiles(csv_text: str) -> dict[tuple[str, str], dict[str, float]]:
    """(variable, sex) -> {"p1": ..., "p99": ...} from ``ansur2-percentiles.csv``."""
    rows = csv.DictReader(io.StringIO(csv_text))
    return {(row["variable"], row["sex"]): {p: float(row[p]) for p in PERCENTILES} for row in rows}


def derive_reference_table(csv_text: str) -> dict[str, dict[str, Any]]:
    """Standard measurement -> {"ansur", "source", "low", "high", "male": {p: mm}, "female": {p: mm}}."""
    ansur = read_ansur_percentiles(csv_text)
    return {name: _derive_entry(name, ansur) for name in DERIVATIONS}


def _derive_entry(name: str, ansur: dict[tuple[str, str], dict[str, float]]) -> dict[str, Any]:
    minuend, subtrahend = DERIVATIONS[name]
    by_sex = {sex: {p: _derived_value(ansur, sex, p, minuend, subtrahend) for p in PERCENTILES} for sex in SEXES}
    low = min(by_sex[sex]["p1"] for sex in SEXES)
    high = max(by_sex[sex]["p99"] for sex in SEXES)
    expression = minuend if subtrahend is None else f"{minuend} - {subtrahend}"
    source = f"ANSUR II {expression}: women's p1 to men's p99"
    if subtrahend is not None:
        source += " (difference of percentiles: approximate)"
    if name == "knee_girth":
        high = round((ansur["calfcircumference", "male"]["p99"] + ansur["thighcircumference", "male"]["p99"]) / 2, 1)
        source = (
            "no ANSUR II variable: calf girth percentiles; wide range from women's p1 calf girth to halfway "
            "between men's p99 calf and thigh girths"
        )
    return {"ansur": expression, "source": source, "low": low, "high": high, **by_sex}


def _derived_value(ansur, sex: str, percentile: str, minuend: str, subtrahend: str | None) -> float:
    value = ansur[minuend, sex][percentile]
    if subtrahend is not None:
        value -= ansur[subtrahend, sex][percentile]
    return round(value, 1)


def render_reference_yaml(table: dict[str, dict[str, Any]]) -> str:
    """The text of ``data/reference_ranges.yaml`` for a derived table."""
    lines = [
        "# Adult reference values for dqtool's standard measurements, in millimetres. Generated: do not edit;",
        "# regenerate with `python -m dqtool.individualize.reference ansur2-percentiles.csv` (see reference.py).",
        f"source: {_quoted(SOURCE)}",
        "measurements:",
    ]
    for name, entry in table.items():
        lines += [
            f"  {name}:",
            f"    ansur: {_quoted(entry['ansur'])}",
            f"    source: {_quoted(entry['source'])}",
            f"    low: {entry['low']}",
            f"    high: {entry['high']}",
        ]
        lines += [f"    {sex}: {{{', '.join(f'{p}: {entry[sex][p]}' for p in PERCENTILES)}}}" for sex in SEXES]
    return "\n".join(lines) + "\n"


def _quoted(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


# --- the packaged table -----------------------------------------------------------------------------------------------


def load_reference_table() -> dict[str, dict[str, Any]]:
    """The packaged table (``data/reference_ranges.yaml``), as :func:`derive_reference_table` returns it."""
    text = resources.files(__package__).joinpath("data", "reference_ranges.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)["measurements"]


def _ranges(table: dict[str, dict[str, Any]]) -> dict[str, Range]:
    return {
        name: Range(
            float(e["low"]),
            float(e["high"]),
            float(e["male"]["p50"]),
            float(e["female"]["p50"]),
            str(e["source"]),
            {sex: {p: float(e[sex][p]) for p in PERCENTILES} for sex in SEXES},
        )
        for name, e in table.items()
    }


def percentile_targets(sex: str, percentile: str) -> dict[str, float]:
    """The ANSUR II value (mm) of every standard measurement for one sex ("male"/"female") and percentile
    ("p5", "p50", "p95"; "p1" and "p99" too), e.g. the 5th-percentile woman or the 95th-percentile man."""
    if sex not in SEXES:
        raise ValueError(f"sex must be one of {', '.join(SEXES)}, not {sex!r}")
    if percentile not in PERCENTILES:
        raise ValueError(f"percentile must be one of {', '.join(PERCENTILES)}, not {percentile!r}")
    return {name: float(entry[sex][percentile]) for name, entry in _TABLE.items()}


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m dqtool.individualize.reference ansur2-percentiles.csv", file=sys.stderr)
        return 2
    with open(argv[0], encoding="utf-8") as handle:
        sys.stdout.write(render_reference_yaml(derive_reference_table(handle.read())))
    return 0


if __name__ == "__main__":  # regenerating: the packaged table may be missing or stale, so do not load it
    sys.exit(main(sys.argv[1:]))

_TABLE = load_reference_table()
REFERENCE: dict[str, Range] = _ranges(_TABLE)
