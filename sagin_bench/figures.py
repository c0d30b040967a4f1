"""The report's figures (PNG, matplotlib): the trade-off of energy per bit against demand met, the performance
profiles, and per family the paper's figures from the stored traces of the leaderboard's solvers.

Every figure is meant to be read at a glance: only what can be read is labelled (the top solver of each solver family,
and the user's own solvers), no legend sits over data, and no two lines in one panel share a colour.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import BoundaryNorm, ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from PIL import Image  # noqa: E402

from .scenario import Scenario  # noqa: E402
from .selection import CHOSEN_ON_VALIDATION  # noqa: E402

FAMILY_STYLE: dict[str, tuple[str, str]] = {"model-based": ("tab:blue", "o"), "marl": ("tab:orange", "^"),
                                            "heuristic": ("tab:green", "s")}
"""Colour and marker of each solver family (anything else: grey x)."""
FAMILY_LABELS: dict[str, str] = {"model-based": "model-based", "marl": "MARL", "heuristic": "heuristic"}
"""How the figures name each solver family."""
OTHER_STYLE = ("tab:gray", "x")
YOURS_STYLE = ("k", "*")
"""The user's own solvers (``--also``) in the trade-off plots."""
PROFILE_LINES_PER_FAMILY = 3
"""Solvers per solver family a profile panel draws."""
PROFILE_WIDTHS = (5.0, 3.0, 1.6)
"""Line widths in a panel's drawing order (the rest as the last): the best model-based lines, which often
coincide at 1, stay visible as a thin line over a thick one."""
PROFILE_STYLES: dict[str, str] = {"model-based": "-", "marl": "--", "heuristic": "-."}
"""Line style of each solver family in the profiles (the colour is the solver's)."""
SOLVER_PALETTE: tuple[str, ...] = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
                                   "#17becf", "#bcbd22", "#7f7f7f", "#000000", "#aec7e8", "#98df8a", "#ffbb78")
"""Distinct colours, one per solver of a profile figure."""
TRADEOFF = "tradeoff.png"
PROFILE = "profile.png"
TRADEOFF_X = ("demand met (%) = 100 − the tables' mean relative shortfall: mean over runs and GTs of "
              "min(1, delivered / demand)")
"""The trade-off's x axis: the complement of the tables' shortfall column (more demand met to the right)."""
TRADEOFF_Y = "energy per bit (µJ/bit), C2-feasible runs"
BELOW_BOUND = "below the certified bound: only C2-infeasible plans"
BELOW_BOUND_STYLE = {"facecolor": "0.9", "edgecolor": "0.75", "hatch": "///", "linewidth": 0}
REPRESENTATIVE = "large: its solver family's representative in the tables"
REPRESENTATIVE_CHOSEN = " (chosen on validation)"


def style_of(solver_family: str) -> tuple[str, str]:
    """Colour and marker of ``solver_family``."""
    return FAMILY_STYLE.get(solver_family, OTHER_STYLE)


def family_bound_j(df: pd.DataFrame, family: str) -> float:
    """Mean over the family's recorded instances of the certified lower bound ``epb_lower_bound_j`` (J/bit)."""
    rows = df[(df["family"] == family) & (df["status"] == "ok")]
    if "epb_lower_bound_j" not in rows or rows.empty:
        return math.nan
    return float(rows.groupby("instance")["epb_lower_bound_j"].first().mean())


REPORT_DPI = 100
"""Resolution of the report's figures: their 9-point text (``FONT``) is 12.5 px, legible at the committed size."""


PNG_COLOURS = 256
"""Palette size of a committed PNG: a line plot's anti-aliased edges need no more, and the file is a third of
matplotlib's RGBA one."""


def save_figure(fig: plt.Figure, path: Path, dpi: int = 72) -> None:
    """Write ``fig`` as a small reproducible PNG (``dpi``, no software stamp, ``palette_png``) and close it."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, metadata={"Software": None})
    plt.close(fig)
    path.write_bytes(palette_png(buffer.getvalue()))


def palette_png(png: bytes) -> bytes:
    """``png`` (bytes of any PNG) as an optimised palette PNG of at most ``PNG_COLOURS`` colours, no dithering
    (the same input gives the same bytes). Octree, not median cut: median cut spends its palette on the shades of
    large areas (confidence bands) and merges thin lines' colours; octree keeps every hue and fewer edge shades,
    so the file is a third smaller (the committed PNGs: 2.34 MB median cut, 1.60 MB octree)."""
    image = Image.open(io.BytesIO(png)).convert("RGB")
    out = io.BytesIO()
    image.quantize(PNG_COLOURS, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(
        out, format="PNG", optimize=True)
    return out.getvalue()


# ---- the trade-off ------------------------------------------------------------------------------------

FONT = 9
"""Smallest text size of the report's figures (pt), legible at the committed size."""


def key_columns(labels: Sequence[str], width_in: float, most: int = 5) -> int:
    """Columns of a figure key of ``labels`` (``FONT`` pt) that fit ``width_in`` inches: each column as wide as
    the longest label (a character about 0.6 em) and its line (about 3 em); at most ``most``, at least 1."""
    column_in = (0.6 * max(map(len, labels), default=1) + 3.0) * FONT / 72
    return max(1, min(most, len(labels), int(width_in / column_in)))


def _points(rows: pd.DataFrame) -> pd.DataFrame:
    """The plottable ``aggregate`` rows with x (demand met, %) and y (µJ/bit, the ranking's energy: over the
    C2-feasible runs, over all runs where none is C2-feasible) and ``feasible`` (some run is C2-feasible)."""
    rows = rows[rows["rank"].notna() & np.isfinite(rows["epb_mean_j"].to_numpy(dtype=float))]
    feasible = rows["feasible_share"] > 0
    y = np.where(feasible, rows["epb_feasible_mean_j"], rows["epb_mean_j"]) * 1e6
    low = np.where(feasible, rows["epb_feasible_ci_low_j"], rows["epb_ci_low_j"]) * 1e6
    high = np.where(feasible, rows["epb_feasible_ci_high_j"], rows["epb_ci_high_j"]) * 1e6
    return rows.assign(x=100 * (1 - rows["shortfall_mean"]), y=y, y_low=low, y_high=high, feasible=feasible)


def _limits(points: pd.DataFrame, bound_j: float) -> tuple[float, float, float, float]:
    """x and y limits around ``points`` and the bound: x never past 100 % (at least 2 points wide), y padded."""
    x_lo = min(float(points["x"].min()), 98.0)
    ys = [*points["y"], *([bound_j * 1e6] if math.isfinite(bound_j) else [])]
    y_lo, y_hi = min(ys), max(ys)
    pad_y = max(0.02 * y_hi, 0.08 * (y_hi - y_lo))
    return x_lo - 0.06 * (100 - x_lo), 100.0, y_lo - pad_y, y_hi + pad_y


def _draw_bound(ax: plt.Axes, bound_j: float) -> None:
    """The bound as a dashed line over a hatched region below it (reachable only by C2-infeasible plans)."""
    if math.isfinite(bound_j):
        ax.axhspan(0, bound_j * 1e6, zorder=0, **BELOW_BOUND_STYLE)
        ax.axhline(bound_j * 1e6, color="k", linestyle="--", linewidth=0.9, zorder=1)


def _draw_points(ax: plt.Axes, points: pd.DataFrame, highlighted: set[str], bars: bool) -> None:
    """Each point in its solver family's colour (the user's black), hollow where no run is C2-feasible, the
    ``highlighted`` ones larger (with 95 % bootstrap bars when ``bars``); drawn over the frame, never under it."""
    for r in points.itertuples():
        mine = r.solver in highlighted
        colour, marker = YOURS_STYLE if r.yours else style_of(r.solver_family)
        if bars and mine and math.isfinite(r.shortfall_ci_low) and math.isfinite(r.y_low):
            xerr = [[r.x - 100 * (1 - r.shortfall_ci_high)], [100 * (1 - r.shortfall_ci_low) - r.x]]
            ax.errorbar(r.x, r.y, xerr=xerr, yerr=[[r.y - r.y_low], [r.y_high - r.y]], fmt="none", ecolor=colour,
                        elinewidth=0.8, alpha=0.6, zorder=2, clip_on=False)
        ax.plot(r.x, r.y, marker=marker, color=colour, linestyle="none", zorder=5 if mine else 4, clip_on=False,
                markersize=(10 if r.yours else 8) if mine else 5, markerfacecolor=colour if r.feasible else "white")


def _label_column(ax: plt.Axes, points: pd.DataFrame) -> None:
    """Names of ``points`` in a column right of the axes, spread so no two overlap, each joined to its point."""
    if points.empty:
        return
    y_lo, y_hi = ax.get_ylim()
    order = points.sort_values("y")
    frac = ((order["y"] - y_lo) / (y_hi - y_lo)).clip(0.0, 1.0).to_numpy(dtype=float, copy=True)
    gap = min(0.09, 1.0 / max(1, len(frac)))
    for i in range(1, len(frac)):
        frac[i] = max(frac[i], frac[i - 1] + gap)
    frac -= max(0.0, frac[-1] - 1.0)
    for r, f in zip(order.itertuples(), frac, strict=True):
        name = f"{r.label}{' (yours)' if r.yours else ''}{'' if r.policy_trained else ' (untrained)'}: {r.y:.2f}"
        ax.annotate(name, (r.x, r.y), xytext=(1.04, f), textcoords="axes fraction", fontsize=FONT, va="center",
                    annotation_clip=False, arrowprops={"arrowstyle": "-", "color": "0.6", "lw": 0.5})


def _tradeoff_legend(fig: plt.Figure, points: pd.DataFrame, loc: str) -> None:
    """The key of the trade-off plots outside the axes (``loc``: ``outside upper center`` or ``… lower …``):
    only the entries the figure draws."""
    kinds = set(points["solver_family"][~points["yours"].astype(bool)])
    handles = [plt.Line2D([], [], marker=m, color=c, linestyle="none", markersize=8, label=FAMILY_LABELS[f])
               for f, (c, m) in FAMILY_STYLE.items() if f in kinds]
    if (~points["feasible"]).any():
        handles.append(plt.Line2D([], [], marker="o", color="0.3", markerfacecolor="white", linestyle="none",
                                  label="no C2-feasible run: energy over all runs"))
    if points["highlighted"].any():
        chosen = "chosen_on" in points and (points["chosen_on"][points["highlighted"]] == CHOSEN_ON_VALIDATION).any()
        handles.append(plt.Line2D([], [], marker="o", color="0.3", markersize=8, linestyle="none",
                                  label=REPRESENTATIVE + (REPRESENTATIVE_CHOSEN if chosen else "")))
    if points["yours"].astype(bool).any():
        handles.append(plt.Line2D([], [], marker="*", color="k", markersize=10, linestyle="none", label="yours"))
    handles += [plt.Line2D([], [], color="k", linestyle="--", label="certified bound (mean over instances)"),
                Patch(label=BELOW_BOUND, **BELOW_BOUND_STYLE)]
    fig.legend(handles=handles, loc=loc, ncol=key_columns([h.get_label() for h in handles], fig.get_figwidth(), 4),
               fontsize=FONT, frameon=False)


def _tradeoff_axes(ax: plt.Axes, points: pd.DataFrame, bound_j: float) -> None:
    """Limits (``_limits``), ticks no further than 100 %, and the text size."""
    if not points.empty:
        x0, x1, y0, y1 = _limits(points, bound_j)
        ax.set(xlim=(x0, x1), ylim=(y0, y1))
    ax.tick_params(labelsize=FONT)


def plot_tradeoff(rows: pd.DataFrame, bound_j: float, highlighted: set[str], title: str, path: Path) -> None:
    """One family's trade-off: every solver as a point, demand met (%) against the ranking's energy per bit
    (C2-feasible runs; all runs, hollow, where none is), coloured by solver family, each named in a column on the
    right; the ``highlighted`` solvers (each solver family's representative, the user's) larger, with 95 %
    bootstrap bars. ``rows``: ``aggregate`` rows with ``label`` (the name to print) and ``yours`` columns."""
    points = _points(rows)
    points = points.assign(highlighted=points["solver"].isin(highlighted))
    fig, ax = plt.subplots(figsize=(10, max(4.8, 0.2 * len(points) + 1.5)), layout="constrained")
    _draw_bound(ax, bound_j)
    _draw_points(ax, points, highlighted, bars=True)
    _tradeoff_axes(ax, points, bound_j)
    _label_column(ax, points)
    ax.set_xlabel(TRADEOFF_X, fontsize=FONT)
    ax.set_ylabel(TRADEOFF_Y, fontsize=FONT)
    ax.set_title(title, fontsize=FONT + 1)
    _tradeoff_legend(fig, points, "outside lower center")
    save_figure(fig, path, REPORT_DPI)


def plot_tradeoff_grid(rows_by_family: Mapping[str, pd.DataFrame], bounds_j: Mapping[str, float],
                       highlighted: Mapping[str, set[str]], path: Path) -> None:
    """Small multiples, one panel per family, of its ``highlighted`` solvers only (each solver family's
    representative, the user's), each point named; the family pages have every solver."""
    families = sorted(rows_by_family)
    cols = min(4, len(families))
    nrows = math.ceil(len(families) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(4.2 * cols, 3.4 * nrows + 1.0), squeeze=False,
                             layout="constrained")
    drawn = []
    for ax, family in zip(axes.ravel(), families, strict=False):
        points = _points(rows_by_family[family])
        points = points[points["solver"].isin(highlighted[family])].assign(highlighted=False)
        drawn.append(points)
        _draw_bound(ax, bounds_j[family])
        _draw_points(ax, points, highlighted[family], bars=False)
        _tradeoff_axes(ax, points, bounds_j[family])
        for r in points.itertuples():
            left = r.x > (ax.get_xlim()[0] + ax.get_xlim()[1]) / 2
            ax.annotate(r.label, (r.x, r.y), xytext=(-7 if left else 7, 0), textcoords="offset points",
                        ha="right" if left else "left", va="center", fontsize=FONT)
        ax.set_title(family, fontsize=FONT + 1)
    for ax in axes.ravel()[len(families):]:
        ax.set_visible(False)
    fig.supxlabel(TRADEOFF_X, fontsize=FONT)
    fig.supylabel(TRADEOFF_Y, fontsize=FONT)
    if drawn:
        _tradeoff_legend(fig, pd.concat(drawn), "outside upper center")
    save_figure(fig, path, REPORT_DPI)


# ---- performance profiles -----------------------------------------------------------------------------

def profile_lines(profile: pd.DataFrame, solver_families: Mapping[str, str]) -> list[str]:
    """The solvers a profile panel draws: per solver family the ``PROFILE_LINES_PER_FAMILY`` with the largest
    area under their profile (solvers never within the grid's largest tau left out), best first."""
    area = profile.mean(axis=1)
    lines = []
    for family in FAMILY_STYLE:
        mine = [s for s in profile.index if solver_families.get(s) == family and area[s] > 0]
        lines += sorted(mine, key=lambda s: (-area[s], s))[:PROFILE_LINES_PER_FAMILY]
    return lines


def solver_colours(solvers: Sequence[str]) -> dict[str, Any]:
    """A distinct colour per solver (``SOLVER_PALETTE`` in order of ``solvers``; cycled past its length)."""
    return {s: SOLVER_PALETTE[i % len(SOLVER_PALETTE)] for i, s in enumerate(dict.fromkeys(solvers))}


def _tau_limit(profile: pd.DataFrame, solvers: Sequence[str]) -> float:
    """The smallest tau of the grid by which every drawn profile has reached its final value, padded, so the
    panel spends its width where the curves change (at least 1.1, at most the grid's end)."""
    taus = np.asarray(profile.columns, dtype=float)
    last = max((taus[np.argmax(profile.loc[s].to_numpy() >= profile.loc[s].iloc[-1])] for s in solvers),
               default=taus[-1])
    return float(min(taus[-1], max(1.1, 1 + 1.15 * (last - 1))))


def plot_profiles(profiles: Mapping[str, pd.DataFrame], solver_families: Mapping[str, str], problems: Mapping[str, int],
                  path: Path) -> None:
    """One panel per profile (title: its key, e.g. a family or ``all families``), tau on x up to where its curves
    stop changing, the share of instances within tau x the best C2-feasible plan on y (shared); one colour per
    solver across panels and a line style per solver family, named in one key above the panels. Coincident
    curves stay visible: the first ones are drawn thicker (``PROFILE_WIDTHS``)."""
    names = list(profiles)
    cols = min(4, len(names))
    nrows = math.ceil(len(names) / cols)
    drawn = {name: profile_lines(profiles[name], solver_families) for name in names}
    colours = solver_colours([s for name in names for s in drawn[name]])
    width_in = max(7.0, 4.0 * cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(width_in, 3.6 * nrows + 1.2), squeeze=False, sharey=True,
                             layout="constrained")
    for ax, name in zip(axes.ravel(), names, strict=False):
        profile = profiles[name]
        taus = np.asarray(profile.columns, dtype=float)
        lines = drawn[name]
        for i, solver in enumerate(lines):
            ax.step(taus, profile.loc[solver].to_numpy(), where="post", color=colours[solver],
                    linestyle=PROFILE_STYLES.get(solver_families.get(solver, ""), "-"),
                    lw=PROFILE_WIDTHS[i] if i < len(PROFILE_WIDTHS) else PROFILE_WIDTHS[-1])
        if not lines:
            ax.text(0.5, 0.5, "no C2-feasible plan\non any instance", ha="center", va="center", fontsize=FONT,
                    transform=ax.transAxes)
        absent = [FAMILY_LABELS[f] for f in FAMILY_STYLE if lines
                  and any(solver_families.get(s) == f for s in profile.index)
                  and not any(solver_families.get(s) == f for s in lines)]     # solver families without a curve
        why = f"\nno curve: no {' or '.join(absent)} solver within τ = {taus[-1]:g}" if absent else ""
        ax.set(xlim=(1 - 0.02 * (_tau_limit(profile, lines) - 1), _tau_limit(profile, lines)), ylim=(-0.04, 1.06))
        ax.set_title(f"{name} ({problems[name]} instances){why}", fontsize=FONT + 1)
        ax.tick_params(labelsize=FONT)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    handles = [plt.Line2D([], [], color=c, lw=2, linestyle=PROFILE_STYLES.get(solver_families.get(s, ""), "-"),
                          label=f"{s} ({FAMILY_LABELS.get(solver_families.get(s, ''), '?')})")
               for s, c in colours.items()]
    ncol = key_columns([h.get_label() for h in handles], width_in)
    fig.legend(handles=handles, loc="outside upper center", ncol=ncol, fontsize=FONT, frameon=False)
    fig.supxlabel("τ: energy per bit within τ × the best C2-feasible plan on the instance", fontsize=FONT)
    fig.supylabel("share of instances within τ (infeasible runs never)", fontsize=FONT)
    save_figure(fig, path, REPORT_DPI)


# ---- the paper's figures from traces ------------------------------------------------------------------

FIGURES: tuple[tuple[str, str], ...] = (
    ("trajectory_2d.png", "trajectories, top view"),
    ("trajectory_3d.png", "UAV 0 in 3-D"),
    ("cdf_throughput.png", "throughput CDF"),
    ("cdf_energy.png", "energy CDF"),
    ("votes.png", "GT votes (M16)"),
    ("ris_phases.png", "RIS phases, slot {slot}"),
    ("ma.png", "antenna positions (M8)"),
)
"""The figures drawn per family, with their alt texts (short: each figure's own title says what it draws)."""


CDF_WIDTHS = (3.4, 2.2, 1.2)
"""Line widths of a CDF figure's solvers in drawing order (the rest as the last): where two CDFs coincide
(a constant energy per slot, a rate at its cap) the later line runs inside the earlier one."""
VOTE_AREA = 36.0
"""Marker area (pt²) of a vote that every UAV cast in ``votes.png``; one UAV's vote a quarter of it."""


UAV_COLOURS: tuple[tuple[float, float, float], ...] = (*plt.get_cmap("tab20").colors, *plt.get_cmap("tab20b").colors,
                                                      *plt.get_cmap("tab20c").colors)
"""One colour per UAV index in the top view (60 distinct, then repeated)."""


def fleet_cells(trace: Mapping[str, Any]) -> np.ndarray:
    """Every UAV's waypoints ``[N+1, J, 2]`` (cells) from a trace's ``uav_cells``; a trace written before it kept
    UAV 0 alone (``uav0_cells``), which comes back as ``[N+1, 1, 2]``."""
    if "uav_cells" in trace:
        return np.asarray(trace["uav_cells"], dtype=float)
    return np.asarray(trace["uav0_cells"], dtype=float)[:, None, :]


def _panel_title(solver: str, solver_family: str) -> str:
    return f"{solver} ({FAMILY_LABELS.get(solver_family, solver_family)})"


def plot_family(sc: Scenario, family: str, instance: int, traces: Mapping[str, dict[str, Any]],
                solver_families: Mapping[str, str], out_dir: Path) -> None:
    """Draw the family's ``FIGURES`` from the traces of its top solvers (``traces``: solver -> trace, at most one
    solver per solver family, so the family colours tell them apart), as small multiples with a title per panel."""
    out_dir.mkdir(parents=True, exist_ok=True)
    g = sc.grid
    gts = np.asarray(sc.gts.positions_m)
    solvers: Sequence[str] = list(traces)
    n = len(solvers)

    def colour(solver: str) -> str:
        return style_of(solver_families.get(solver, ""))[0]

    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.4, 4.4), squeeze=False, sharex=True, sharey=True,
                             layout="constrained")
    uav_colours = [UAV_COLOURS[j % len(UAV_COLOURS)] for j in range(sc.num_uavs)]
    drawn = 1
    for ax, solver in zip(axes[0], solvers, strict=True):
        paths = fleet_cells(traces[solver]) * g.cell_m                          # [N+1, J, 2] m
        drawn = paths.shape[1]
        ax.scatter(gts[:, 0], gts[:, 1], marker="x", color="k", s=18, zorder=3)
        ax.scatter(*sc.ris.position_m[:2], marker="D", color="tab:purple", zorder=3)
        for j in range(drawn):       # one UAV (an older trace): the solver family's colour, as in the 3-D view
            tint = uav_colours[j] if drawn > 1 else colour(solver)
            ax.plot(paths[:, j, 0], paths[:, j, 1], color=tint, lw=1.2)
            ax.plot(*paths[0, j], marker="o", color=tint, markersize=4)
            ax.plot(*paths[-1, j], marker="s", markeredgecolor=tint, markerfacecolor="none", markersize=6)
        pad = 0.02 * max(g.nx, g.ny) * g.cell_m        # a path along the grid's edge stays visible
        ax.set(aspect="equal", xlim=(-pad, g.nx * g.cell_m + pad), ylim=(-pad, g.ny * g.cell_m + pad))
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=FONT)
        ax.tick_params(labelsize=FONT)
    fig.supxlabel("x (m)", fontsize=FONT)
    fig.supylabel("y (m)", fontsize=FONT)
    if drawn > 1:
        index = plt.cm.ScalarMappable(norm=BoundaryNorm(np.arange(drawn + 1) - 0.5, drawn),
                                      cmap=ListedColormap(uav_colours[:drawn]))
        bar = fig.colorbar(index, ax=axes[0].tolist(), shrink=0.8, ticks=range(0, drawn, max(1, drawn // 8)))
        bar.set_label("UAV", fontsize=FONT)
        bar.ax.tick_params(labelsize=FONT)
    which = f"all {sc.num_uavs} UAVs" if drawn == sc.num_uavs else f"UAV 0 of {sc.num_uavs} (the trace keeps UAV 0)"
    fig.suptitle(f"{family} instance {instance}: {which}; dot: start, hollow square: end; GTs (x), RIS (diamond)",
                 fontsize=FONT + 1)
    save_figure(fig, out_dir / "trajectory_2d.png", REPORT_DPI)

    top_m = max(float(np.max(np.asarray(traces[s]["uav0_levels"]))) for s in solvers) * g.level_m
    fig = plt.figure(figsize=(4.6 * n + 0.8, 4.6), layout="constrained")
    for i, solver in enumerate(solvers):
        ax3 = fig.add_subplot(1, n, i + 1, projection="3d")
        xy = np.asarray(traces[solver]["uav0_cells"]) * g.cell_m
        z = np.asarray(traces[solver]["uav0_levels"]) * g.level_m
        ax3.plot(xy[:, 0], xy[:, 1], z, color=colour(solver), lw=1.4)
        ax3.scatter(xy[0, 0], xy[0, 1], z[0], marker="o", color=colour(solver), s=30)
        ax3.scatter(xy[-1, 0], xy[-1, 1], z[-1], marker="s", edgecolors=colour(solver), facecolors="none", s=60)
        ax3.scatter(gts[:, 0], gts[:, 1], np.zeros(len(gts)), marker="x", color="k", s=12)
        ax3.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=FONT)
        ax3.set_xlabel("x (m)", fontsize=FONT)
        ax3.set_ylabel("y (m)", fontsize=FONT)
        ax3.set_zlabel("altitude (m)", fontsize=FONT)
        ax3.set(xlim=(0, g.nx * g.cell_m), ylim=(0, g.ny * g.cell_m), zlim=(0, 1.05 * top_m))
        ax3.tick_params(labelsize=FONT)
    fig.suptitle(f"{family} instance {instance}: UAV 0 trajectory (3-D; dot: start, hollow square: end; shared axes)",
                 fontsize=FONT + 1)
    save_figure(fig, out_dir / "trajectory_3d.png", REPORT_DPI)

    for key, unit, scale, name, what in (
            ("served_rate_bps", "throughput of the scheduled GT (Mbit/s)", 1e-6, "cdf_throughput.png",
             "the scheduled GT's throughput"),
            ("slot_energy_j", "fleet energy per slot (J)", 1.0, "cdf_energy.png", "the fleet's energy per slot")):
        fig, ax = plt.subplots(figsize=(6, 4.2), layout="constrained")
        for i, solver in enumerate(solvers):       # the first thickest: a coincident CDF stays visible
            values = np.sort(np.asarray(traces[solver][key]) * scale)
            ax.step(values, np.arange(1, len(values) + 1) / len(values), where="post", color=colour(solver),
                    label=solver, lw=CDF_WIDTHS[min(i, len(CDF_WIDTHS) - 1)])
        ax.set(xlabel=unit, ylabel="fraction of slots", title=f"{family} instance {instance}: CDF of {what}")
        fig.legend(loc="outside lower center", ncol=max(1, n), fontsize=FONT, frameon=False)
        save_figure(fig, out_dir / name, REPORT_DPI)

    fig, axes = plt.subplots(n, 1, figsize=(7, 1.7 * n + 0.8), sharex=True, sharey=True, squeeze=False,
                             layout="constrained")
    for ax, solver in zip(axes[:, 0], solvers, strict=True):
        votes = np.asarray(traces[solver]["votes"])                             # [N, J] GT index per UAV
        slots = np.repeat(np.arange(1, votes.shape[0] + 1), votes.shape[1])
        (slot, gt), count = np.unique(np.stack([slots, votes.ravel()]), axis=1, return_counts=True)
        ax.plot(np.arange(1, votes.shape[0] + 1), traces[solver]["served_gt"], color="tab:red", lw=1, zorder=2)
        ax.scatter(slot, gt, s=VOTE_AREA * (0.25 + 0.75 * count / votes.shape[1]), facecolors="none",
                   edgecolors="0.4", linewidths=0.6, zorder=3, rasterized=True)
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=FONT, loc="left")
        ax.set_ylabel("GT index", fontsize=FONT)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))      # GT indices: whole numbers
        ax.tick_params(labelsize=FONT)
    axes[-1, 0].set_xlabel("slot n", fontsize=FONT)
    fig.suptitle(f"{family} instance {instance}: the UAVs' GT votes (grey circles, larger: more UAVs)\n"
                 "and the scheduled GT (red, M16)", fontsize=FONT + 1)
    save_figure(fig, out_dir / "votes.png", REPORT_DPI)

    fig, axes = plt.subplots(1, n, figsize=(3.2 * n + 1.2, 3.8), squeeze=False, sharey=True, layout="compressed")
    im = None
    for ax, solver in zip(axes[0], solvers, strict=True):
        phases = np.asarray(traces[solver]["uav0_phases"]).reshape(sc.ris.rows, sc.ris.cols)
        im = ax.imshow(phases.T, origin="lower", cmap="twilight", vmin=-math.pi, vmax=math.pi,
                       interpolation="nearest")
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=FONT)
        ax.set_xlabel("RIS element column (x)", fontsize=FONT)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))    # element indices: whole numbers
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.tick_params(labelsize=FONT)
    axes[0, 0].set_ylabel("RIS element row (y)", fontsize=FONT)
    if im is not None:
        bar = fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8)
        bar.set_label("phase (rad)", fontsize=FONT)
        bar.ax.tick_params(labelsize=FONT)
    slot = next(iter(traces.values()))["phase_slot"]
    off = "; a_RIS = 0: the RIS reflects nothing, so its phases have no effect (M11)" if sc.ris.amplitude == 0 else ""
    fig.suptitle(f"{family}: UAV 0's RIS phases at slot {slot} (x right, y up){off}", fontsize=FONT + 1)
    save_figure(fig, out_dir / "ris_phases.png", REPORT_DPI)

    positions = sc.num_ma_positions
    cmap = ListedColormap(plt.get_cmap("tab20" if positions > 10 else "tab10").colors[:positions])
    norm = BoundaryNorm(np.arange(-0.5, positions), positions)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.7 * n + 1.0), sharex=True, squeeze=False, layout="constrained")
    for ax, solver in zip(axes[:, 0], solvers, strict=True):
        ma = np.asarray(traces[solver]["ma"]).T
        im = ax.imshow(ma, aspect="auto", cmap=cmap, norm=norm, interpolation="nearest")
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=FONT, loc="left")
        ax.set_ylabel("UAV", fontsize=FONT)
        ax.tick_params(labelsize=FONT)
    bar = fig.colorbar(im, ax=axes.ravel().tolist(), ticks=range(positions))
    bar.set_label("MA position index (M8)", fontsize=FONT)
    bar.ax.tick_params(labelsize=FONT)
    axes[-1, 0].set_xlabel("slot n", fontsize=FONT)
    fixed = "; one position: the antenna is fixed" if positions == 1 else ""
    fig.suptitle(f"{family} instance {instance}: movable-antenna position per UAV and slot{fixed}", fontsize=FONT + 1)
    save_figure(fig, out_dir / "ma.png", REPORT_DPI)


# ---- the findings page --------------------------------------------------------------------------------

FINDINGS_FONT = 10
"""Text size of the findings' figures (pt), legible at the committed size."""
DODGE = {"model-based": -0.22, "marl": 0.0, "heuristic": 0.22}
"""Vertical offset of each solver family's point within a family's row of ``plot_winners``."""


def plot_winners(tops: pd.DataFrame, path: Path) -> None:
    """Per family (rows, shared by both panels) each solver family's representative (``tops``: ``leaders`` rows):
    its C2-feasible share (%) on the left, its gap to the certified bound on its C2-feasible runs on the right,
    each point named; a representative without a C2-feasible run has no gap, and says so."""
    families = sorted(tops["family"].unique(), reverse=True)
    rows = {f: i for i, f in enumerate(families)}
    fig, (share, gap) = plt.subplots(1, 2, figsize=(12, 0.75 * len(families) + 1.6), sharey=True,
                                     layout="constrained")
    top_gap = float(np.nanmax(tops["gap_feasible_mean"].to_numpy(dtype=float), initial=1.5))
    for r in tops.itertuples():
        colour, marker = style_of(r.solver_family)
        y = rows[r.family] + DODGE.get(r.solver_family, 0.0)
        x = 100 * r.feasible_share
        share.plot(x, y, marker=marker, color=colour, linestyle="none", markersize=8)
        share.annotate(r.solver, (x, y), xytext=(-6 if x > 50 else 6, 0), textcoords="offset points",
                       ha="right" if x > 50 else "left", va="center", fontsize=9)
        if math.isfinite(r.gap_feasible_mean):
            gap.plot(r.gap_feasible_mean, y, marker=marker, color=colour, linestyle="none", markersize=8)
            gap.annotate(r.solver, (r.gap_feasible_mean, y), xytext=(6, 0), textcoords="offset points",
                         va="center", fontsize=9)
        else:
            gap.annotate(f"{r.solver}: no C2-feasible run", (1.0, y), xytext=(4, 0), textcoords="offset points",
                         va="center", fontsize=9, color=colour)
    share.set(xlim=(-4, 104), yticks=range(len(families)), yticklabels=families, ylim=(-0.6, len(families) - 0.4))
    share.set_xlabel("C2-feasible runs (%): every GT's demand met", fontsize=FINDINGS_FONT)
    gap.set(xlim=(0.98, top_gap + 0.35 * (top_gap - 1) + 0.05))
    gap.set_xlabel("gap: energy per bit / certified lower bound, C2-feasible runs (1 = optimal)",
                   fontsize=FINDINGS_FONT)
    gap.axvline(1.0, color="k", linestyle="--", linewidth=0.9)
    for ax in (share, gap):
        ax.tick_params(labelsize=FINDINGS_FONT)
        ax.grid(axis="x", alpha=0.3)
        for i in range(1, len(families)):
            ax.axhline(i - 0.5, color="0.85", linewidth=0.8)
    handles = [plt.Line2D([], [], marker=m, color=c, linestyle="none", markersize=8, label=FAMILY_LABELS[f])
               for f, (c, m) in FAMILY_STYLE.items() if f in set(tops["solver_family"])]
    fig.legend(handles=handles, loc="outside upper center", ncol=len(handles), fontsize=FINDINGS_FONT,
               frameon=False, title="each family's representative of", title_fontsize=FINDINGS_FONT)
    save_figure(fig, path, REPORT_DPI)


DNF_Y = -8.0
"""Where ``plot_sizes`` marks a size a solver family did not finish: a band below 0 % (no plan, nothing met)."""


LABEL_GAP = 6.5
"""Least vertical distance (percentage points) between two point names at one size in ``plot_sizes``."""


def _stacked_labels(points: Sequence[tuple[float, float, str, str]]) -> list[tuple[float, float, float, str, str]]:
    """Where ``plot_sizes`` writes each point's name: above and right of the point, pushed up at each size until
    no two names are closer than ``LABEL_GAP`` (the lowest point's name first); ``(J, y, name y, name, colour)``."""
    placed: list[tuple[float, float, float, str, str]] = []
    for j in sorted({p[0] for p in points}):
        floor = -math.inf
        for _, y, solver, colour in sorted((p for p in points if p[0] == j), key=lambda p: p[1]):
            label_y = max(y + LABEL_GAP / 2, floor + LABEL_GAP)
            placed.append((j, y, label_y, solver, colour))
            floor = label_y
    return placed


def plot_sizes(rows: pd.DataFrame, path: Path) -> None:
    """Demand met (%, mean over runs of 1 − the relative shortfall) against J, one line per solver family through
    its first-ranked solver at each size (``rows``: ``sagin_bench.findings.size_rows``), each point named, filled
    where every run was C2-feasible; a size where the family did not finish is an x in a band below 0 %."""
    from matplotlib.ticker import NullLocator, ScalarFormatter

    fig, ax = plt.subplots(figsize=(10, 5.6), layout="constrained")
    labels: list[tuple[float, float, str, str]] = []          # (J, demand met %, solver, colour)
    for kind, group in rows.sort_values("uavs").groupby("solver_family", sort=False):
        colour, marker = style_of(str(kind))
        done = group[~group["dnf"]]
        met = 100 * (1 - done["shortfall_mean"])
        ax.plot(done["uavs"], met, color=colour, linewidth=1.4, label=FAMILY_LABELS.get(str(kind), str(kind)))
        for r, y in zip(done.itertuples(), met, strict=True):
            ax.plot(r.uavs, y, marker=marker, color=colour, markersize=8,
                    markerfacecolor=colour if r.feasible_share == 1 else "white")
            labels.append((float(r.uavs), float(y), str(r.solver), colour))
        for r in group[group["dnf"]].itertuples():
            ax.plot(r.uavs, DNF_Y, marker="x", color=colour, markersize=9, markeredgewidth=2)
            ax.annotate(r.solver, (r.uavs, DNF_Y), xytext=(8, 0), textcoords="offset points", ha="left",
                        va="center", fontsize=9, color=colour)
    for j, y, label_y, solver, colour in _stacked_labels(labels):
        ax.annotate(solver, (j, y), xytext=(j * 1.04, label_y), textcoords="data", ha="left", va="center",
                    fontsize=9, color=colour, zorder=4, bbox={"fc": "white", "ec": "none", "alpha": 0.85, "pad": 0.4})
    ax.axhspan(DNF_Y - 6, -2, color="0.93", zorder=0)
    ax.annotate("did not finish", (0.005, DNF_Y), xycoords=("axes fraction", "data"), va="center", fontsize=9,
                color="0.3")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sorted(rows["uavs"].unique()))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set(ylim=(DNF_Y - 6, 100 + LABEL_GAP * 3.5), yticks=range(0, 101, 20),
           xlim=(min(rows["uavs"]) / 1.3, max(rows["uavs"]) * 1.9))
    ax.set_xlabel("UAVs J (the GTs and the area grow with J)", fontsize=FINDINGS_FONT)
    ax.set_ylabel("demand met (%): mean over runs and GTs", fontsize=FINDINGS_FONT)
    ax.tick_params(labelsize=FINDINGS_FONT)
    ax.grid(alpha=0.3)
    handles = [*ax.get_legend_handles_labels()[0],
               plt.Line2D([], [], marker="o", color="0.3", markerfacecolor="0.3", linestyle="none",
                          label="every run C2-feasible"),
               plt.Line2D([], [], marker="o", color="0.3", markerfacecolor="white", linestyle="none",
                          label="some run misses a demand"),
               plt.Line2D([], [], marker="x", color="0.3", linestyle="none", label="did not finish")]
    fig.legend(handles=handles, loc="outside upper center", ncol=3, fontsize=FINDINGS_FONT, frameon=False)
    save_figure(fig, path, REPORT_DPI)
