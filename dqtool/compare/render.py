"""The ``dqtool compare`` picture: one shaded panel per method, one camera, one colour bar, the figures as text.

Headless and deterministic: matplotlib's Agg canvas (no display, no GPU, no pyplot state), matplotlib's default
style whatever the user's matplotlibrc says, and a PNG without the Software/timestamp metadata, so the same
comparison gives the same bytes.  Surfaces are drawn by the painter's algorithm: every triangle projected
orthographically, back faces of closed meshes culled, the rest sorted far to near into one PolyCollection.

This module imports matplotlib; only ``dqtool compare`` (and the quality benchmark) import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import matplotlib
import matplotlib.style
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PolyCollection
from matplotlib.colors import TwoSlopeNorm
from matplotlib.figure import Figure

from .figures import is_closed
from .session import Comparison, MethodResult

PANEL_WIDTH = 2.8  # inches per method panel
HEIGHT = 4.0  # inches
BAR_WIDTH = 1.25  # inches for the colour bar column
DPI = 100
TITLE, MESH_BOTTOM, MESH_TOP = 3.55, 1.0, 3.36  # inches from the bottom: panel titles, mesh area of every panel
TILT_DEG = 30.0  # the camera turns this far about the parent limb from the bend axis
FRAME = 3.5  # the view holds the vertices within this many joint radii of the joint (rest pose)
COLOURMAP = "coolwarm"
COLOUR_UNITS = "asset units"
LIGHT = np.array([0.35, 0.55, 0.75])  # in camera coordinates (right, up, toward the viewer)


@dataclass(frozen=True)
class Camera:
    """An orthographic camera: ``target`` ``(3,)``, unit ``right``, ``up`` and ``back`` (toward the viewer)."""

    target: np.ndarray
    right: np.ndarray
    up: np.ndarray
    back: np.ndarray

    def project(self, points: np.ndarray) -> np.ndarray:
        """``(..., 3)`` world points -> ``(..., 3)`` (screen x, screen y, depth toward the viewer)."""
        offset = np.asarray(points, dtype=np.float64) - self.target
        return np.stack([offset @ self.right, offset @ self.up, offset @ self.back], axis=-1)


@dataclass(frozen=True)
class Layout:
    """The picture's size in pixels and each method panel's box ``(x0, y0, x1, y1)`` in pixels, top-left origin."""

    width: int
    height: int
    panels: list[tuple[str, tuple[int, int, int, int]]]
    colour_range: tuple[float, float]


def unit(vector: np.ndarray) -> np.ndarray:
    length = float(np.linalg.norm(vector))
    return vector / length if length > 1e-12 else np.zeros(3)


def perpendicular(up: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``up``: the world axis least aligned with it, made orthogonal."""
    axis = np.eye(3)[int(np.argmin(np.abs(up)))]
    return unit(axis - (axis @ up) * up)


def camera_for(comparison: Comparison) -> Camera:
    """Look at the posed joint along its bend axis turned ``TILT_DEG`` about the screen's up: world +y (glTF's up),
    or the parent limb when +y is within 15 degrees of the bend axis; an unbent joint is seen from the side of up
    least aligned with a world axis."""
    pose, joint = comparison.pose, comparison.joint
    heads = pose.posed_globals[:, :3, 3]
    parent = int(pose.parents[joint.index])
    up = np.array([0.0, 1.0, 0.0])
    if abs(joint.bend_axis @ up) > np.cos(np.radians(15.0)) and parent >= 0:
        limb = unit(heads[joint.index] - heads[parent])
        up = limb if limb.any() else perpendicular(joint.bend_axis)
    back = unit(joint.bend_axis - (joint.bend_axis @ up) * up)
    back = back if back.any() else perpendicular(up)
    turn = np.radians(TILT_DEG)
    back = unit(np.cos(turn) * back + np.sin(turn) * np.cross(up, back))
    return Camera(heads[joint.index], np.cross(up, back), up, back)


def visible_triangles(camera: Camera, posed: np.ndarray, triangles: np.ndarray, closed: bool):
    """Projected triangles far to near: ``(T', 3, 2)`` screen corners, ``(T',)`` shade in [0, 1], ``(T',)`` int64
    indices into ``triangles``."""
    corners = camera.project(posed[triangles])  # (T, 3, 3)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    facing = normals[:, 2]
    keep = np.flatnonzero(facing > 0) if closed else np.arange(len(triangles))
    light = LIGHT / np.linalg.norm(LIGHT)
    lit = normals[keep] @ light
    shade = 0.45 + 0.55 * (np.maximum(lit, 0.0) if closed else np.abs(lit))
    order = np.argsort(corners[keep, :, 2].mean(axis=1), kind="stable")
    keep = keep[order]
    return corners[keep, :, :2], shade[order], keep


def framed(comparison: Comparison) -> np.ndarray:
    """``(N,)`` bool: the vertices within ``FRAME`` joint radii of the joint at rest (all when none is)."""
    rest, joint = comparison.pose.rest, comparison.joint
    near = np.linalg.norm(rest - comparison.pose.rest_globals[joint.index, :3, 3], axis=1) <= FRAME * joint.radius
    return near if near.any() else np.ones(len(rest), dtype=bool)


def framing(camera: Camera, comparison: Comparison) -> tuple[np.ndarray, np.ndarray]:
    """Screen centre ``(2,)`` and half size ``(2,)`` holding the framed vertices of every method's pose."""
    near, joint = framed(comparison), comparison.joint
    screen = np.concatenate([camera.project(r.posed[near])[:, :2] for r in comparison.results])
    low, high = screen.min(axis=0), screen.max(axis=0)
    return (low + high) / 2, np.maximum((high - low) / 2, 1e-9 + 1e-6 * joint.radius)


def colour_norm(comparison: Comparison) -> TwoSlopeNorm:
    """Shared diverging scale centred on 0: from the deepest sink to the largest bulge over every method's
    framed vertices (at least a thousandth of the joint radius each way)."""
    near = framed(comparison)
    values = np.concatenate([r.radial_change[near] for r in comparison.results])
    floor = 1e-3 * max(comparison.joint.radius, 1e-12)
    return TwoSlopeNorm(vcenter=0.0, vmin=min(float(values.min()), -floor), vmax=max(float(values.max()), floor))


def figure_lines(result: MethodResult) -> list[str]:
    """The figures written under a panel."""
    f = result.figures
    volume = "n/a (open mesh)" if f.volume_ratio is None else f"{f.volume_ratio:.4f}"
    lines = [
        f"volume ratio {volume}",
        f"bulge max {f.bulge_max:.4f} r, mean {f.bulge_mean:.4f} r",
        f"collapse min {f.collapse:.4f} r, mean {f.collapse_mean:.4f} r",
        f"seam {f.seam:.4f}",
    ]
    if f.self_intersection is not None:
        lines.append(f"self-intersection {100 * f.self_intersection:.2f}% of area")
    if result.ms_per_frame is not None:
        lines.append(f"time {result.ms_per_frame:.3g} ms/frame")
    return lines


def header(comparison: Comparison) -> str:
    """Two lines: what was posed, and the joint."""
    joint = comparison.joint
    source = Path(comparison.source).name if comparison.source else "asset"
    animation = f", animation {comparison.animation!r}" if comparison.animation else ""
    how = "" if joint.given else " (the most bent)"
    return (
        f"{source}{animation}, t = {comparison.time:.4g} s\n"
        f"joint {joint.name!r}{how}: {joint.bend_deg:.1f}° bend, joint radius r = {joint.radius:.3g}"
    )


def draw_panel(
    figure: Figure,
    box: tuple[float, float, float, float],
    result: MethodResult,
    camera: Camera,
    comparison: Comparison,
    norm,
    cmap,
    view: tuple[np.ndarray, np.ndarray],
) -> None:
    """One method's panel: title, shaded surface coloured by radial change, figures."""
    left, width = box[0], box[2]
    width_in, height_in = box[2] * figure.get_figwidth(), box[3] * figure.get_figheight()
    axes = figure.add_axes(box)
    axes.set_axis_off()
    centre, half = view
    scale = 1.08 * max(half[0] / (width_in / 2), half[1] / (height_in / 2))
    axes.set_xlim(centre[0] - scale * width_in / 2, centre[0] + scale * width_in / 2)
    axes.set_ylim(centre[1] - scale * height_in / 2, centre[1] + scale * height_in / 2)
    triangles = comparison.pose.triangles
    corners, shade, keep = visible_triangles(camera, result.posed, triangles, is_closed(triangles))
    values = result.radial_change[triangles[keep]].mean(axis=1)
    colours = cmap(norm(values))
    colours[:, :3] *= shade[:, None]
    axes.add_collection(PolyCollection(corners, facecolors=colours, edgecolors=colours, linewidths=0.3))
    figure.text(left + width / 2, TITLE / HEIGHT, result.name, ha="center", va="top", fontsize=10, weight="bold")
    for k, line in enumerate(figure_lines(result)):
        figure.text(left + 0.02 * width, (MESH_BOTTOM - 0.1 - 0.17 * k) / HEIGHT, line, fontsize=7.5, va="top")


def render(comparison: Comparison, path: str | Path, panel_width: float = PANEL_WIDTH) -> Layout:
    """Draw ``comparison`` into a PNG at ``path`` (width ``panel_width`` inches per method, ``DPI`` dots per inch).

    Returns:
        the :class:`Layout` of what was drawn.
    """
    count = len(comparison.results)
    width = count * panel_width + BAR_WIDTH
    camera = camera_for(comparison)
    view = framing(camera, comparison)
    norm = colour_norm(comparison)
    panels = []
    with matplotlib.style.context("default"):
        figure = Figure(figsize=(width, HEIGHT), dpi=DPI)
        FigureCanvasAgg(figure)
        cmap = matplotlib.colormaps[COLOURMAP]
        figure.text(0.05 / width, 1 - 0.05 / HEIGHT, header(comparison), fontsize=8.5, va="top", linespacing=1.3)
        for k, result in enumerate(comparison.results):
            box = (
                (k * panel_width + 0.05) / width,
                MESH_BOTTOM / HEIGHT,
                (panel_width - 0.1) / width,
                (MESH_TOP - MESH_BOTTOM) / HEIGHT,
            )
            draw_panel(figure, box, result, camera, comparison, norm, cmap, view)
            panels.append((result.name, pixel_box(k * panel_width, (k + 1) * panel_width)))
        bar = figure.add_axes(
            ((count * panel_width + 0.2) / width, MESH_BOTTOM / HEIGHT, 0.16 / width, (MESH_TOP - MESH_BOTTOM) / HEIGHT)
        )
        colourbar = figure.colorbar(ScalarMappable(norm=norm, cmap=cmap), cax=bar)
        colourbar.set_label(f"radial change d − r ({COLOUR_UNITS})", fontsize=8, labelpad=2)
        colourbar.set_ticks([norm.vmin, norm.vmin / 2, 0.0, norm.vmax / 2, norm.vmax])
        colourbar.ax.tick_params(labelsize=7)
        figure.text(
            (count * panel_width + 0.05) / width,
            (MESH_BOTTOM - 0.12) / HEIGHT,
            "red: outward\nblue: inward",
            fontsize=7,
            va="top",
        )
        figure.savefig(path, format="png", dpi=DPI, metadata={"Software": None})
    return Layout(int(round(width * DPI)), int(round(HEIGHT * DPI)), panels, (float(norm.vmin), float(norm.vmax)))


def pixel_box(left_in: float, right_in: float) -> tuple[int, int, int, int]:
    return int(round(left_in * DPI)), 0, int(round(right_in * DPI)), int(round(HEIGHT * DPI))
