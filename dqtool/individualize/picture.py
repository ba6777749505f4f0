"""A picture of a twin to check by eye (``individualize --report-png``, ``dqtool report``): front and side views of
the template and the twin at one scale, every measurement drawn where it was taken, and the report's table.

Each length (and extent) is a segment between its two joints, each girth the tape loop where it was measured (the
hull round the cross-section, as :mod:`.sections` measures it), the stature a bar beside the body; on the twin they
are coloured by how much of the tolerance the residual used (:data:`WITHIN` shades), a miss in :data:`MISS`, and
on the template in grey.  Headless and deterministic like ``dqtool compare``: matplotlib's Agg canvas and default
style, a PNG without Software metadata, so the same report gives the same bytes.

This module imports matplotlib (the ``compare`` extra); only the commands that draw import it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UsageError
from .measure import RestGeometry
from .sections import tape_loop

MISS = "#d7191c"
WITHIN = ("#1a9641", "#a6d96a", "#fdae61")  # residual within a third, two thirds, all of the tolerance
TEMPLATE = "#7f7f7f"
BODY = "#b4c0cc"
DPI = 100
PANEL = 2.6  # inches per view
TABLE = 5.2  # inches for the table
HEIGHT = 6.2
THUMB = 1.8  # inches per view in a contact-sheet cell


def require_matplotlib(what: str) -> None:
    """Raise before any work is done when the pictures cannot be drawn.

    Raises:
        UsageError: matplotlib (the ``compare`` extra) is not installed.
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError as error:
        raise UsageError(
            f"{what} draws with matplotlib, which is missing ({error}): pip install 'dqtool[compare]'"
        ) from None


def colour(row: dict[str, Any]) -> str:
    """A report row's colour: the miss colour, or the shade of the share of its tolerance it used."""
    if not row["within_tolerance"]:
        return MISS
    used = abs(row["residual"]) / row["tolerance"] if row["tolerance"] else 0.0
    return WITHIN[min(int(used * 3), 2)]


def views(up: np.ndarray) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``[(name, right, screen up)]``: front (looking along -z for +y up) and side (from the body's left)."""
    if up[2] > 0.5:  # +z up: front looks along +y
        return [("front", np.array([1.0, 0, 0]), up), ("side", np.array([0, -1.0, 0]), up)]
    return [("front", np.array([1.0, 0, 0]), up), ("side", np.array([0, 0, 1.0]), up)]


def marks(geometry: RestGeometry, rows: list[dict[str, Any]], lookup_site) -> list[tuple[dict, np.ndarray]]:
    """Per report row, the polyline to draw in world space: a bone segment, a tape loop, or a stature bar."""
    out = []
    heights = geometry.points @ geometry.up
    for row in rows:
        site = lookup_site(row)
        if row["kind"] == "height" or site is None or site.start is None:
            low = geometry.points[np.argmin(heights)]
            top = low + (heights.max() - heights.min()) * geometry.up
            out.append((row, np.stack([low, top])))
            continue
        start, end = (geometry.node_positions[geometry.lookup[j]] for j in (site.start, site.end))
        if site.at is None:
            out.append((row, np.stack([start, end])))
            continue
        bone = end - start
        loop = tape_loop(geometry.points, geometry.triangles, start + site.at * bone, bone)
        out.append((row, np.concatenate([loop, loop[:1]]) if len(loop) else np.stack([start, start])))
    return out


def render_report(
    path,
    report: dict[str, Any],
    template: RestGeometry,
    twin: RestGeometry,
    lookup_site,
) -> None:
    """Write the picture of one report as PNG.

    Args:
        path: a file path or a binary file object.
        report: the report (rows in ``measurements``).
        template, twin: their rest geometries (the profile's joint lookup set).
        lookup_site: report row -> the profile :class:`~.profiles.Site` it was measured at (None: a height).
    """
    import matplotlib
    import matplotlib.style
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = report["measurements"]
    shapes = {"template": marks(template, rows, lookup_site), "twin": marks(twin, rows, lookup_site)}
    panels = [
        (which, geometry, view)
        for view in views(twin.up)
        for which, geometry in (("template", template), ("twin", twin))
    ]
    scale = _common_frame([g for _, g, _ in panels], views(twin.up))
    width = 4 * PANEL + TABLE
    with matplotlib.style.context("default"):
        figure = Figure(figsize=(width, HEIGHT), dpi=DPI)
        FigureCanvasAgg(figure)
        figure.text(0.1 / width, 1 - 0.1 / HEIGHT, _title(report), fontsize=9, va="top", linespacing=1.4)
        for k, (which, geometry, (name, right, up)) in enumerate(panels):
            axes = figure.add_axes((k * PANEL / width, 0.3 / HEIGHT, PANEL / width, (HEIGHT - 1.0) / HEIGHT))
            _draw_view(axes, geometry, shapes[which], right, up, scale, which == "template")
            axes.set_title(f"{which}, {name}", fontsize=8)
        _draw_table(figure, rows, 4 * PANEL / width, width)
        figure.savefig(path, format="png", dpi=DPI, metadata={"Software": None})


def _common_frame(geometries: list[RestGeometry], view_list) -> tuple[float, float, float, float]:
    """``(x0, x1, y0, y1)`` in mm (x round each view's centre) holding every view of every geometry, with the
    panels' own aspect, so that every view is drawn at one scale."""
    half_width, low, high = 0.0, np.inf, -np.inf
    for geometry in geometries:
        for _, right, up in view_list:
            screen = geometry.points @ np.stack([right, up]).T * geometry.mm_per_unit
            centre = float(np.median(screen[:, 0]))
            half_width = max(half_width, float(np.abs(screen[:, 0] - centre).max()))
            low, high = min(low, float(screen[:, 1].min())), max(high, float(screen[:, 1].max()))
    margin = 0.06 * (high - low)
    low, high, half_width = low - margin, high + margin, half_width + 60.0  # room for the stature bar
    aspect = PANEL / (HEIGHT - 1.0)  # panel width / height
    if 2 * half_width > aspect * (high - low):
        grow = (2 * half_width / aspect - (high - low)) / 2
        low, high = low - grow, high + grow
    half_width = aspect * (high - low) / 2
    return -half_width, half_width, low, high


def _draw_view(axes, geometry: RestGeometry, shapes, right, up, frame, plain: bool) -> None:
    basis = np.stack([right, up]).T * geometry.mm_per_unit
    screen = geometry.points @ basis
    centre = float(np.median(screen[:, 0]))
    axes.scatter(screen[:, 0] - centre, screen[:, 1], s=0.4, c=BODY, marker=".", linewidths=0, rasterized=True)
    left_edge = float((screen[:, 0] - centre).min())
    for row, polyline in shapes:
        line = polyline @ basis
        xs = line[:, 0] - centre
        if row["kind"] == "height":  # a bar beside the body, not through it
            xs = np.full(len(line), left_edge - 35.0)
        axes.plot(
            xs,
            line[:, 1],
            color=TEMPLATE if plain else colour(row),
            linewidth=1.3 if row["kind"] != "height" else 2.5,
            solid_capstyle="round",
        )
    axes.set_xlim(frame[0], frame[1])
    axes.set_ylim(frame[2], frame[3])
    axes.set_xticks([])
    axes.set_yticks([])
    for spine in axes.spines.values():
        spine.set_visible(False)


def _title(report: dict[str, Any]) -> str:
    subject = report.get("subject") or "(no subject code)"
    misses = [r for r in report["measurements"] if not r["within_tolerance"]]
    verdict = f"{len(misses)} outside tolerance" if misses else "every measurement within tolerance"
    return (
        f"{subject}: profile {report['profile']['name']}, {len(report['measurements'])} measurements, {verdict}; "
        f"fit rounds {report['fit']['rounds']}\n"
        "twin: lengths as segments between their joints, girths as the tape where measured; colour = residual / "
        "tolerance: dark green < 1/3, light green < 2/3, orange <= 1, red outside"
    )


def _draw_table(figure, rows: list[dict[str, Any]], left: float, width: float) -> None:
    header = f"{'measurement':<22}{'side':<6}{'target':>8}{'achieved':>9}{'resid.':>8}{'tol.':>6}"
    top = 1 - 0.75 / HEIGHT
    step = min(0.17, (HEIGHT - 1.2) / max(len(rows) + 1, 1)) / HEIGHT
    size = 7.0 if step * HEIGHT >= 0.15 else 6.0
    figure.text(left + 0.1 / width, top, header, fontsize=size, family="DejaVu Sans Mono", va="top", weight="bold")
    for k, row in enumerate(rows, 1):
        text = (
            f"{row['name'][:21]:<22}{row['side']:<6}{row['target']:>8.1f}{row['achieved']:>9.1f}"
            f"{row['residual']:>+8.2f}{row['tolerance']:>6.1f}"
        )
        figure.text(
            left + 0.1 / width,
            top - k * step,
            text,
            fontsize=size,
            family="DejaVu Sans Mono",
            va="top",
            color=colour(row),
        )
    figure.text(left + 0.1 / width, 0.15 / HEIGHT, "all values in mm (residual = achieved - target)", fontsize=7)


def twin_views(picture: np.ndarray) -> np.ndarray:
    """The twin's front and side panels cut from a report picture ``(H, W, C)`` (the contact sheet's cell)."""
    top, bottom = int(0.55 * DPI), int((HEIGHT - 0.3) * DPI)
    front = picture[top:bottom, int(PANEL * DPI) : int(2 * PANEL * DPI)]
    side = picture[top:bottom, int(3 * PANEL * DPI) : int(4 * PANEL * DPI)]
    return np.concatenate([front, side], axis=1)


def render_contact_sheet(path, pictures: list[tuple[str, str | Path, bool]], columns: int = 4) -> None:
    """A grid of the subjects' twins (front and side, cut from each report picture ``(subject, png, passed)``),
    labelled, a subject with a miss labelled in the miss colour."""
    import matplotlib
    import matplotlib.image
    import matplotlib.style
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    columns = max(1, min(columns, len(pictures)))
    rows = max(1, -(-len(pictures) // columns))
    cell_w, label = 2 * THUMB, 0.3
    cell_h = cell_w * (HEIGHT - 0.85) / (2 * PANEL) + label
    with matplotlib.style.context("default"):
        figure = Figure(figsize=(columns * cell_w, rows * cell_h), dpi=DPI)
        FigureCanvasAgg(figure)
        for k, (subject, png, passed) in enumerate(pictures):
            r, c = divmod(k, columns)
            bottom = 1 - (r + 1) * cell_h / (rows * cell_h)
            axes = figure.add_axes((c / columns, bottom, 1 / columns, (cell_h - label) / (rows * cell_h)))
            axes.imshow(twin_views(matplotlib.image.imread(str(png))), interpolation="antialiased")
            axes.set_axis_off()
            figure.text(
                (c + 0.5) / columns,
                1 - (r * cell_h + 0.05) / (rows * cell_h),
                f"{subject}: {'within tolerance' if passed else 'MISSED'}",
                ha="center",
                va="top",
                fontsize=10,
                color="black" if passed else MISS,
                weight="bold",
            )
        figure.savefig(path, format="png", dpi=DPI, metadata={"Software": None})


def draw_twin(path, report: dict[str, Any], template, twin, profile) -> None:
    """:func:`render_report` for a template and twin :class:`~dqtool.model.Asset` measured with ``profile``."""
    from .measure import rest_geometry

    def lookup_site(row: dict[str, Any]):
        definition = profile.definitions.get(row["name"])
        if definition is None or row["kind"] == "height":
            return None
        return definition.site(row["side"])

    render_report(path, report, rest_geometry(template, profile), rest_geometry(twin, profile), lookup_site)
