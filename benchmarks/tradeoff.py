"""Bulge against volume on the bent cylinder: every method's trade-off curve on one plot.

Run from the repository root::

    python -m benchmarks.tradeoff            # print the table, replace the "## Bulge against volume" section of
                                             # RESULTS.md and draw docs/images/tradeoff.png (needs matplotlib)
    python -m benchmarks.tradeoff --no-write # print only

The fixture cylinder of ``benchmarks.quality`` (r = 1, 80 rings x 32 segments, sigma = 0.63) bent 90° and 120°.
Each method with a knob is posed along it (``benchmarks.quality.SWEEPS``: the strength of dqs-bc, dqs-bcx and
bulgefree, the volume step's outward budget ``swell`` of dqs-tube); the others are one point.  The plot also draws
the volume of the tube of radius r around the bent skeleton (what a surface that neither bulges nor crosses itself
can hold) and of the same tube widened to 1.01 r within 2 r of the joint (the most a surface meeting the 0.01 r
bulge target can hold without crossing itself), estimated by Monte Carlo (:func:`tube_volume_ratio`).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from dqtool import plugins
from dqtool.io.files import atomic_output

from .quality import BULGE_TARGET, CASES, IMAGES, SWEEPS, VOLUME_TARGET, pose_case
from .results import RESULTS, write_section

COMMAND = "python -m benchmarks.tradeoff"
BENDS = ("90°", "120°")
SAMPLES = 4_000_000
"""Monte Carlo points per tube volume (standard error about 0.0004 of the rest volume)."""


def tube_volume_ratio(bend_deg: float, widen: float = 0.0, samples: int = SAMPLES, seed: int = 0) -> float:
    """Volume of the points within r (``(1 + widen) r`` within 2 r of the joint) of the cylinder's bent skeleton,
    between its flat end caps, over the rest volume ``8 π r³`` (r = 1, length 8, the joint at the middle)."""
    rng = np.random.default_rng(seed)
    turn = np.radians(bend_deg)
    start, joint, end = np.array([0.0, -4.0, 0.0]), np.zeros(3), np.array([-4 * np.sin(turn), 4 * np.cos(turn), 0.0])
    low, high = np.array([-4.2, -4.2, -1.02]), np.array([1.1, 4.2, 1.02])
    inside = 0
    for begin in range(0, samples, 1_000_000):
        points = rng.uniform(low, high, (min(1_000_000, samples - begin), 3))
        distance = np.minimum(segment_distance(points, start, joint), segment_distance(points, joint, end))
        limit = np.where(np.linalg.norm(points - joint, axis=1) <= 2.0, 1.0 + widen, 1.0)
        between_caps = ((points - start) @ (joint - start) >= 0) & ((points - end) @ (end - joint) <= 0)
        inside += int(((distance <= limit) & between_caps).sum())
    return float(inside / samples * np.prod(high - low) / (8 * np.pi))


def closed_form_ratio(bend_deg: float, widen: float = 0.0) -> float:
    """:func:`tube_volume_ratio` in closed form (docs/compensation-beyond.md, "Why 120° cannot keep 1% of its
    volume"): the cylinder cut along the bisector plane (a miter joint) keeps the rest volume ``8 π r³``; the tube
    of radius r is that miter with its outer corner rounded, ``(4/3) r³ (tan(θ/2) - θ/2)`` less; widening it within
    2 r of the joint adds about ``((1 + widen)² - 1) π r² · 2√3 r`` (the surface within 2 r of the joint runs
    ``√3 r`` along each bone), an estimate that ignores the rounded corner."""
    half = np.radians(bend_deg) / 2
    corner = 4.0 / 3.0 * (np.tan(half) - half)
    widened = ((1.0 + widen) ** 2 - 1.0) * np.pi * 2.0 * np.sqrt(3.0)
    return float(1.0 + (widened - corner) / (8 * np.pi))


def segment_distance(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """``(N,)`` distance of ``(N, 3)`` points to one segment."""
    span = end - start
    along = np.clip((points - start) @ span / (span @ span), 0.0, 1.0)
    return np.linalg.norm(points - start - along[:, None] * span, axis=1)


def curves(methods: dict) -> dict[str, dict[str, list[tuple[float | None, float, float, float]]]]:
    """Per bend, per method: ``(knob value or None, bulge max, volume ratio, self-intersection)`` points."""
    out: dict = {}
    for bend in BENDS:
        out[bend] = {}
        for name, method in methods.items():
            if name in SWEEPS:
                option, values = SWEEPS[name]
                settings = [(value, {option: str(value)}) for value in values]
            else:
                settings = [(None, {})]
            points = []
            for value, options in settings:
                f = pose_case(CASES[bend], {name: method}, options)[name]
                points.append((value, f.bulge_max, f.volume_ratio, f.self_intersection))
            out[bend][name] = points
    return out


def draw(data: dict, bounds: dict, path) -> None:
    """Both bends side by side: volume ratio (x) against bulge max (y), one curve per method."""
    import matplotlib.style
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with matplotlib.style.context("default"):
        figure = Figure(figsize=(12, 5), dpi=100)
        FigureCanvasAgg(figure)
        axes = figure.subplots(1, len(data))
        for ax, (bend, methods) in zip(np.atleast_1d(axes), data.items()):
            ax.axhspan(0, BULGE_TARGET, xmin=0, xmax=1, color="#e6f2e6", zorder=0)
            ax.axvspan(1 - VOLUME_TARGET, 1 + VOLUME_TARGET, color="#e6ecf7", zorder=0)
            for label, value, style in (("tube r", bounds[bend][0], ":"), ("tube 1.01 r", bounds[bend][1], "--")):
                ax.axvline(value, color="grey", linestyle=style, linewidth=1)
                ax.text(value, 0.152, label, rotation=90, fontsize=7, color="grey", va="top", ha="right")
            for name, points in methods.items():
                volume = [p[2] for p in points]
                bulge = [p[1] for p in points]
                dashed = name == "dqs-bcx"  # it lies on dqs-bc's curve without twist or third bone
                ax.plot(
                    volume,
                    bulge,
                    marker="x" if dashed else "o",
                    markersize=4,
                    linestyle="--" if dashed else "-",
                    label=name,
                )
            ax.set_title(f"bent cylinder {bend} (sigma 0.63)")
            ax.set_xlabel("volume ratio (posed / rest)")
            ax.set_ylabel("bulge max (r)")
            ax.set_ylim(-0.005, 0.155)
            ax.set_xlim(0.925, 1.012)
            ax.grid(True, linewidth=0.3)
        axes[0].legend(fontsize=8, loc="upper left")
        figure.text(
            0.5,
            0.01,
            "green band: bulge <= 0.01 r; blue band: volume within 1%; lines: the volume of the tube of radius r "
            "around the bent skeleton, and of the same tube 1.01 r wide within 2 r of the joint",
            ha="center",
            fontsize=8,
        )
        figure.tight_layout(rect=(0, 0.04, 1, 1))
        figure.savefig(path, format="png", metadata={"Software": None})


def section(data: dict, bounds: dict) -> str:
    lines = ["| bend | method | knob | bulge max | volume | self-int |", "|---|---|---|---:|---:|---:|"]
    for bend, methods in data.items():
        for name, points in methods.items():
            knob = SWEEPS[name][0] if name in SWEEPS else ""
            for value, bulge, volume, crossing in points:
                shown = "" if value is None else f"{knob} {value:g}"
                lines.append(f"| {bend} | {name} | {shown} | {bulge:.4f} | {volume:.4f} | {crossing:.4f} |")
    bound_lines = "\n".join(
        f"- {bend}: tube of radius r {r:.4f} (closed form {closed_form_ratio(degrees):.4f}), widened to 1.01 r "
        f"within 2 r of the joint {wide:.4f} (estimate {closed_form_ratio(degrees, BULGE_TARGET):.4f})"
        for bend, (r, wide) in bounds.items()
        for degrees in [CASES[bend]["bend_deg"]]
    )
    return (
        "## Bulge against volume\n\n"
        f"Reproduce from the repository root with `{COMMAND}`; the plot is `docs/images/tradeoff.png`.\n\n"
        "The fixture cylinder of the Quality section bent 90° and 120°, each method along its knob (dqs-bc, dqs-bcx "
        "and bulgefree: strength; dqs-tube: swell, the volume step's outward budget in r), the others at their "
        "defaults. Volume a surface can hold without crossing itself (Monte Carlo, 4M points, standard error about "
        "0.0004; in brackets the closed form of `benchmarks.tradeoff.closed_form_ratio`: the miter joint keeps the "
        "rest volume, the tube of radius r lacks its outer corner, (4/3) r³ (tan(θ/2) - θ/2)):\n\n"
        f"{bound_lines}\n\n"
        f"{chr(10).join(lines)}\n"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog=COMMAND, description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md and the plot alone")
    args = parser.parse_args(argv)
    methods = {k: v for k, v in sorted(plugins.skinning_methods().items()) if k != "rigid"}
    data = curves(methods)
    bounds = {
        bend: (tube_volume_ratio(CASES[bend]["bend_deg"]), tube_volume_ratio(CASES[bend]["bend_deg"], BULGE_TARGET))
        for bend in BENDS
    }
    text = section(data, bounds)
    print(text)
    if not args.no_write:
        path = IMAGES / "tradeoff.png"
        with atomic_output(path) as staged:
            draw(data, bounds, staged)
        print(f"wrote {path}")
        write_section(text, "## Bulge against volume")
        print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
