"""The summary picture and table of a closed-loop run (they only read :mod:`dynslam.records`).

:func:`write_summary_png` draws the final map (metres, origin lower left), the estimated and the
true robot trajectory, the people's true tracks, the detected object centres coloured by track,
the goals and the stops; beside the map, the legend with a key of the track colours and a box of
the key metrics. It uses a bare
:class:`matplotlib.figure.Figure` on the Agg canvas, never :mod:`matplotlib.pyplot`, so it
touches no global state and may run in any thread.

:func:`format_summary_table` prints metrics as an aligned plain-text table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dynslam.records import RunRecord

__all__ = ["format_summary_table", "panel_lines", "summary_figure", "write_summary_png"]

#: Metrics shown first in the picture's box and the table, when present; others follow.
_KEY_ORDER = (
    "goal_reached",
    "goals_reached",
    "collisions",
    "collisions_at_rest",
    "min_clearance_m",
    "stops",
    "replans",
    "coverage",
    "time_s",
    "cycles",
    "distance_m",
    "ate_rmse_m",
    "cycle_ms_mean",
    "cycle_ms_p95",
)


def _ordered_keys(keys: Sequence[str]) -> list[str]:
    known = [k for k in _KEY_ORDER if k in keys]
    return known + [k for k in keys if k not in known]


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool) or isinstance(v, np.bool_):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if math.isnan(f):
            return "nan"
        if f != 0.0 and (abs(f) >= 1e5 or abs(f) < 1e-3):
            return f"{f:.3g}"
        return f"{f:.3f}".rstrip("0").rstrip(".") if abs(f) < 100 else f"{f:.1f}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, Mapping):
        # A table cell, not a Python repr: replans {"start": 1, "map": 2} as "start 1, map 2".
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    return str(v)


def _occupancy_rgb(cells: np.ndarray) -> np.ndarray:
    """RGB float image: unknown light grey, free white, occupied black (0..100 shaded)."""
    c = np.asarray(cells).astype(np.float32)
    known = (c >= 0) & (c <= 100)
    grey = np.where(known, 1.0 - np.clip(c, 0, 100) / 100.0, 0.78)
    return np.repeat(grey[..., None], 3, axis=2)


#: Tracks given a line of their own in the colour key (the most often detected ones).
_KEYED_TRACKS = 6
#: Goal metrics, which an exploration has no use for.
_GOAL_KEYS = ("goal_reached", "goals_reached", "time_to_goal_s", "path_ratio", "path_exists")


def panel_lines(metrics: Mapping[str, Any], limit: int = 14) -> list[str]:
    """The lines of the metrics box: the key metrics first; an exploration says so instead of
    listing the goal's metrics as "-"."""
    shown = dict(metrics)
    lines = []
    if shown.get("mode") == "explore":
        lines.append("mode: explore")
        for key in (*_GOAL_KEYS, "mode"):
            shown.pop(key, None)
    keys = _ordered_keys(list(shown))[: max(limit - len(lines), 0)]
    return lines + [f"{k}: {_fmt(shown[k])}" for k in keys]


def write_summary_png(run: RunRecord, path: str | Path, *, dpi: int = 110) -> Path:
    """Draw the run's summary picture to ``path`` (PNG) and return the path."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
    except ImportError:
        from dynslam.errors import DynslamError
        from dynslam.viz.rerun import VIZ_HINT

        raise DynslamError(VIZ_HINT.format(what="the summary picture")) from None

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = summary_figure(run, dpi=dpi)
    FigureCanvasAgg(fig)
    fig.savefig(str(path), format="png")
    return path


def summary_figure(run: RunRecord, *, dpi: int = 110) -> Any:
    """The summary as a :class:`matplotlib.figure.Figure`: the map on the left, and beside it,
    not over it, the legend, the key of the track colours and the metrics."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(12.5, 7.5), dpi=dpi)
    grid = fig.add_gridspec(1, 2, width_ratios=(3.3, 1.0))
    ax = fig.add_subplot(grid[0, 0])
    side = fig.add_subplot(grid[0, 1])
    side.axis("off")
    handles: list[Any] = []

    g = run.grid
    if g is not None and np.asarray(g.cells).size:
        cells = np.asarray(g.cells)
        h, w = cells.shape[:2]
        ox, oy = float(g.origin[0]), float(g.origin[1])
        res = float(g.resolution)
        ax.imshow(
            _occupancy_rgb(cells),
            origin="lower",
            extent=(ox, ox + w * res, oy, oy + h * res),
            interpolation="nearest",
            zorder=0,
        )
        # Frame the known part of the map (and everything drawn on it), not the unknown margin
        # a growing grid carries.
        known_y, known_x = np.nonzero(cells != -1)
        if known_x.size:
            pad = 1.0
            ax.set_xlim(ox + known_x.min() * res - pad, ox + (known_x.max() + 1) * res + pad)
            ax.set_ylim(oy + known_y.min() * res - pad, oy + (known_y.max() + 1) * res + pad)

    cmap = _track_cmap()
    for k, (mid, tr) in enumerate(sorted(run.mover_tracks.items())):
        t = np.asarray(tr, dtype=float)
        if t.ndim == 2 and t.shape[0] >= 2:
            ax.plot(t[:, 0], t[:, 1], lw=0.8, alpha=0.7, color=cmap(k % 20), zorder=2)
    if run.mover_tracks:
        handles.append(Line2D([], [], lw=0.8, color=cmap(0), label="people (truth)"))

    oc = np.asarray(run.object_centers, dtype=float).reshape(-1, 2)
    if oc.shape[0]:
        ot = np.asarray(run.object_tracks).reshape(-1)
        if ot.shape[0] != oc.shape[0]:
            ot = np.full(oc.shape[0], -1)
        colors = [cmap(int(t) % 20) if t >= 0 else (0.5, 0.5, 0.5, 0.6) for t in ot]
        ax.scatter(oc[:, 0], oc[:, 1], s=4, c=colors, linewidths=0, zorder=3)
        handles.append(
            Line2D([], [], ls="", marker="o", ms=3, color=colors[0], label="detected objects, by track:")
        )
        ids, counts = np.unique(ot[ot >= 0], return_counts=True)
        keyed = ids[np.argsort(-counts, kind="stable")][:_KEYED_TRACKS]
        for track_id in sorted(int(i) for i in keyed):
            handles.append(Line2D([], [], ls="", marker="o", ms=5, color=cmap(track_id % 20), label=f"  track {track_id}"))
        if ids.size > keyed.size:
            handles.append(Line2D([], [], ls="", label=f"  ({ids.size - keyed.size} more tracks; colours repeat every 20)"))

    if run.true_trajectory is not None:
        tt = np.asarray(run.true_trajectory, dtype=float)
        if tt.ndim == 2 and tt.shape[0] >= 1:
            (ln,) = ax.plot(
                tt[:, 0], tt[:, 1], "--", lw=1.4, color="tab:green", label="robot (truth)", zorder=4
            )
            handles.append(ln)
    tr = np.asarray(run.trajectory, dtype=float)
    if tr.ndim == 2 and tr.shape[0] >= 1:
        (ln,) = ax.plot(
            tr[:, 0], tr[:, 1], "-", lw=1.8, color="tab:blue", label="robot (estimated)", zorder=5
        )
        handles.append(ln)
        ax.plot(tr[0, 0], tr[0, 1], "o", ms=6, color="tab:blue", zorder=6)

    if run.goals:
        gl = np.asarray(run.goals, dtype=float).reshape(-1, 2)
        h_goal = ax.scatter(
            gl[:, 0], gl[:, 1], marker="*", s=160, c="gold", edgecolors="k", linewidths=0.7,
            zorder=7, label="goals",
        )
        handles.append(h_goal)
    if run.stops:
        st = np.asarray(run.stops, dtype=float).reshape(-1, 2)
        h_stop = ax.scatter(
            st[:, 0], st[:, 1], marker="x", s=40, c="red", linewidths=1.5, zorder=8, label="stops"
        )
        handles.append(h_stop)

    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(run.title or "dynslam run")
    ax.grid(True, lw=0.3, alpha=0.5)
    if handles:
        side.legend(handles=handles, loc="upper left", fontsize=8, frameon=False, borderaxespad=0.0)
    if run.metrics:
        side.text(
            0.0, 0.42, "\n".join(panel_lines(run.metrics)), transform=side.transAxes, va="top", ha="left",
            fontsize=8, family="monospace",
            bbox={"boxstyle": "round", "facecolor": "white", "edgecolor": "0.6"},
        )
    fig.tight_layout()
    return fig


def _track_cmap():
    from matplotlib import colormaps

    return colormaps["tab20"]


def format_summary_table(metrics: Mapping[str, Any] | Sequence[Mapping[str, Any]]) -> str:
    """Metrics as an aligned text table.

    One mapping: two columns, metric and value. A sequence of mappings (one per run): one row a
    run, one column a metric (the union of all keys; missing values are "-").
    """
    if isinstance(metrics, Mapping):
        keys = _ordered_keys(list(metrics))
        if not keys:
            return "(no metrics)"
        rows = [(k, _fmt(metrics[k])) for k in keys]
        kw = max(len("metric"), *(len(k) for k, _ in rows))
        vw = max(len("value"), *(len(v) for _, v in rows))
        lines = [f"{'metric':<{kw}}  {'value':>{vw}}", f"{'-' * kw}  {'-' * vw}"]
        lines += [f"{k:<{kw}}  {v:>{vw}}" for k, v in rows]
        return "\n".join(lines)

    runs = list(metrics)
    if not runs:
        return "(no runs)"
    seen: list[str] = []
    for m in runs:
        for k in m:
            if k not in seen:
                seen.append(k)
    keys = _ordered_keys(seen)
    # A text column such as "name" or "scenario" goes first, left-aligned.
    first = [k for k in ("name", "scenario", "run", "title") if k in keys][:1]
    keys = first + [k for k in keys if k not in first]
    cells = [[_fmt(m.get(k)) for k in keys] for m in runs]
    widths = [max(len(k), *(len(r[i]) for r in cells)) for i, k in enumerate(keys)]

    def line(vals: Sequence[str]) -> str:
        out = []
        for i, (v, w) in enumerate(zip(vals, widths)):
            out.append(f"{v:<{w}}" if (first and i == 0) else f"{v:>{w}}")
        return "  ".join(out).rstrip()

    lines = [line(keys), "  ".join("-" * w for w in widths)]
    lines += [line(r) for r in cells]
    return "\n".join(lines)
