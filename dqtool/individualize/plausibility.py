"""Plausibility across one subject's measurements: checks no single value's range can make.

Each check has an id, and a finding is a warning that names both measurements and where they were given (the
file's lines, or a cohort row's columns).  A subject may suppress a check with a reason (a limb difference, an
amputation, lymphoedema): the warning is then left out and the suppression, with its reason, goes to the report.

- **Girth order along a limb** (``wrist_girth<forearm_girth``, ``ankle_girth<calf_girth``,
  ``knee_girth<thigh_girth``, ``calf_girth<thigh_girth``): on the same side, the first must be smaller than the
  second (a tape round the wrist is shorter than round the forearm).
- **Left/right difference** (``sides:NAME``): the two sides of a length (``*_length``) may differ by at most
  :data:`SIDE_SHARE` ``["length"]`` (6%) of their mean, of a girth (``*_girth``) by :data:`SIDE_SHARE` ``["girth"]`` (12%).  Arm
  and leg lengths of healthy adults differ by a few per cent at most; girths more (the dominant arm).
- **Segment against stature** (``stature:NAME``): a limb length over the stature must lie within the range ANSUR II
  shows, widened by :data:`STATURE_MARGIN` (15%).  ANSUR II's public tables give percentiles, not the subjects'
  ratios, so the range is the ratio of the two percentiles at p1, p5, p50, p95 and p99 of each sex (the lowest and
  the highest), widened: approximate, a check for a slip (a length in the wrong column, a digit dropped), not a
  norm.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from .measurement_model import STANDARD_NAMES, UNSIDED_STANDARD_NAMES
from .reference import PERCENTILES, SEXES, load_reference_table

ORDERINGS = (
    ("wrist_girth", "forearm_girth"),
    ("ankle_girth", "calf_girth"),
    ("knee_girth", "thigh_girth"),
    ("calf_girth", "thigh_girth"),
)
SIDE_SHARE = {"length": 0.06, "girth": 0.12}
STATURE_MARGIN = 0.15
SEGMENTS = ("upper_arm_length", "forearm_length", "hand_length", "thigh_length", "shank_length", "foot_length")


def _stature_ratios() -> dict[str, tuple[float, float]]:
    table = load_reference_table()
    out = {}
    for name in SEGMENTS:
        ratios = [table[name][s][p] / table["stature"][s][p] for s in SEXES for p in PERCENTILES]
        out[name] = (min(ratios) * (1 - STATURE_MARGIN), max(ratios) * (1 + STATURE_MARGIN))
    return out


STATURE_RATIOS = _stature_ratios()
"""Segment name -> (lowest, highest) plausible length / stature."""


def check_ids(names: list[str] | None = None) -> list[str]:
    """Every check id (or those about the given measurement names)."""
    ids = [f"{a}<{b}" for a, b in ORDERINGS]
    ids += [f"sides:{n}" for n in _sided_names()]
    ids += [f"stature:{n}" for n in SEGMENTS]
    if names is None:
        return ids
    return [i for i in ids if any(n in i.replace("<", ":").split(":") for n in names)]


def _sided_names() -> list[str]:
    return [n for n in STANDARD_NAMES if n not in UNSIDED_STANDARD_NAMES]


@dataclass(frozen=True)
class Finding:
    """One check that fired: its id, the warning, and the place of its first measurement (``FILE:LINE``,
    ``FILE:ROW``) to start the warning's line with."""

    check: str
    text: str
    place: str = ""

    @property
    def line(self) -> str:
        return f"{self.place}: {self.text}" if self.place else self.text


@dataclass(frozen=True)
class Given:
    """One value as the checks read it: millimetres, where it was given (``line 4``, ``column thigh_girth``) and
    the prefix of a warning that starts with it (``m.yaml:4``, ``cohort.csv:3``)."""

    mm: float
    at: str
    place: str


def unknown_suppression(check: str) -> str | None:
    """What is wrong with a suppression's check id, or None when it is a known one."""
    ids = check_ids()
    if check in ids:
        return None
    close = difflib.get_close_matches(check, ids, n=1, cutoff=0.6)
    return f"{check!r} is not a plausibility check" + (f"; did you mean {close[0]}?" if close else "")


def find(values: dict[tuple[str, str], Given]) -> list[Finding]:
    """Every finding for one subject, in check order (``values``: (name, side) -> what was given; side ``left``,
    ``right`` or ``both``)."""
    return _orderings(values) + _sides(values) + _against_stature(values)


def checked(
    values: dict[tuple[str, str], Given], suppress: dict[str, str]
) -> tuple[list[str], list[dict[str, object]]]:
    """``(warnings, suppressions)``: the findings' lines, less the suppressed checks; one record per suppression
    (``check``, ``reason``, ``suppressed``: the warnings it left out) for the report."""
    findings = find(values)
    warnings = [f.line for f in findings if f.check not in suppress]
    records = [
        {"check": check, "reason": reason, "suppressed": [f.line for f in findings if f.check == check]}
        for check, reason in suppress.items()
    ]
    return warnings, records


def kind_of_name(name: str) -> str | None:
    """The kind a standard measurement name implies (``*_girth``: girth, ``*_length``: length)."""
    for kind in ("girth", "length"):
        if name.endswith(f"_{kind}"):
            return kind
    return None


def _per_side(values, names: tuple[str, ...]) -> dict[str, tuple[tuple[float, str], ...]]:
    """Side label ("" when every value is the same on both sides, as a bare number gives) -> the values of
    ``names`` on that side; only sides that have all of them."""
    found = {}
    for side in ("left", "right", "both"):
        got = tuple(values.get((n, side)) or values.get((n, "both")) for n in names)
        got = tuple((g.mm, g.at, g.place) for g in got) if all(got) else (None,)
        if all(got):
            found[side] = got
    if "left" in found and found.get("left") == found.get("right"):
        return {"": found["left"]}
    if "both" in found and not ({"left", "right"} & found.keys()):
        return {"": found["both"]}
    return {f" ({side})": got for side, got in found.items() if side != "both"}


def _orderings(values) -> list[Finding]:
    out = []
    for smaller, larger in ORDERINGS:
        for label, ((a, a_at, place), (b, b_at, _)) in _per_side(values, (smaller, larger)).items():
            if a >= b:
                out.append(
                    Finding(
                        f"{smaller}<{larger}",
                        f"{smaller}{label} {a:.1f} mm ({a_at}) is not smaller than {larger}{label} {b:.1f} mm "
                        f"({b_at}): a limb's girths shrink toward its end",
                        place,
                    )
                )
    return out


def _sides(values) -> list[Finding]:
    out = []
    names = sorted({n for n, s in values if s == "left"} & {n for n, s in values if s == "right"})
    for name in names:
        share = SIDE_SHARE.get(kind_of_name(name) or "")
        if share is None:
            continue
        left, right = values[name, "left"].mm, values[name, "right"].mm
        left_at, right_at = values[name, "left"].at, values[name, "right"].at
        difference = abs(left - right) / ((left + right) / 2)
        if difference > share:
            out.append(
                Finding(
                    f"sides:{name}",
                    f"{name}: left {left:.1f} mm ({left_at}) and right {right:.1f} mm ({right_at}) differ by "
                    f"{difference:.1%} (more than {share:.0%} of their mean)",
                    values[name, "left"].place,
                )
            )
    return out


def _against_stature(values) -> list[Finding]:
    if ("stature", "both") not in values:
        return []
    out = []
    for name, (low, high) in STATURE_RATIOS.items():
        for label, ((length, at, place), (stature, stature_at, _)) in _per_side(values, (name, "stature")).items():
            ratio = length / stature
            if not low <= ratio <= high:
                out.append(
                    Finding(
                        f"stature:{name}",
                        f"{name}{label} {length:.1f} mm ({at}) is {ratio:.3f} of the stature {stature:.1f} mm "
                        f"({stature_at}); ANSUR II shows {low:.3f}-{high:.3f} (approximate)",
                        place,
                    )
                )
    return out
