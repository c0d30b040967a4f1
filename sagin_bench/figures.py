"""The report's figures (PNG, matplotlib): the trade-off of energy per bit against demand met, the performance
profiles, and per family the paper's figures from the stored traces of the leaderboard's solvers.

Every figure is meant to be read at a glance: only what can be read is labelled (the top solver of each solver family,
and the user's own solvers), no legend sits over data, and no two lines in one panel share a colour.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.patches import Patch, Rectangle  # noqa: E402

from .scenario import Scenario  # noqa: E402

FAMILY_STYLE: dict[str, tuple[str, str]] = {"model-based": ("tab:blue", "o"), "marl": ("tab:orange", "^"),
                                            "heuristic": ("tab:green", "s")}
"""Colour and marker of each solver family (anything else: grey x)."""
FAMILY_LABELS: dict[str, str] = {"model-based": "model-based", "marl": "MARL", "heuristic": "heuristic"}
"""How the figures name each solver family."""
OTHER_STYLE = ("tab:gray", "x")
YOURS_STYLE = ("k", "*")
"""The user's own solvers (``--also``) in the trade-off plots."""
FAMILY_SHADES: dict[str, tuple[str, ...]] = {
    "model-based": ("#1f77b4", "#08306b", "#6baed6"), "marl": ("#ff7f0e", "#a63603", "#fdae6b"),
    "heuristic": ("#2ca02c", "#00441b", "#74c476")}
"""Distinct shades per solver family for the profiles (best first); their number caps the lines per family."""
LINESTYLES = ("-", "--", ":")
TRADEOFF = "tradeoff.png"
PROFILE = "profile.png"
TRADEOFF_X = "demand met: mean over GTs of min(1, delivered / demand)"
TRADEOFF_Y = "energy per bit, all runs (µJ/bit)"
BELOW_BOUND = "below the certified bound: only C2-infeasible plans"
BELOW_BOUND_STYLE = {"facecolor": "0.9", "edgecolor": "0.75", "hatch": "///", "linewidth": 0}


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
"""Resolution of the report's figures (7-point text stays legible)."""


def save_figure(fig: plt.Figure, path: Path, dpi: int = 72) -> None:
    """Write ``fig`` as a small reproducible PNG (``dpi``, no software stamp) and close it."""
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi, metadata={"Software": None})
    plt.close(fig)


# ---- the trade-off ------------------------------------------------------------------------------------

def _points(rows: pd.DataFrame) -> pd.DataFrame:
    """The plottable ``aggregate`` rows with x (demand met) and y (µJ/bit, all runs)."""
    rows = rows[rows["rank"].notna() & np.isfinite(rows["epb_mean_j"].to_numpy(dtype=float))]
    return rows.assign(x=1 - rows["shortfall_mean"], y=rows["epb_mean_j"] * 1e6)


def _zoom_box(points: pd.DataFrame, bound_j: float) -> tuple[float, float, float, float]:
    """x and y limits around ``points`` (the labelled ones) and the bound."""
    x_lo = float(points["x"].min())
    pad_x = max(0.004, 0.15 * (1 - x_lo))
    ys = [*points["y"], *([bound_j * 1e6] if math.isfinite(bound_j) else [])]
    y_lo, y_hi = min(ys), max(ys)
    pad_y = max(0.02 * y_hi, 0.12 * (y_hi - y_lo))
    return x_lo - pad_x, 1 + 0.5 * pad_x, y_lo - pad_y, y_hi + pad_y


def _draw_bound(ax: plt.Axes, bound_j: float) -> None:
    """The bound as a dashed line over a hatched region below it (reachable only by C2-infeasible plans)."""
    if math.isfinite(bound_j):
        ax.axhspan(0, bound_j * 1e6, zorder=0, **BELOW_BOUND_STYLE)
        ax.axhline(bound_j * 1e6, color="k", linestyle="--", linewidth=0.9, zorder=1)


def _draw_points(ax: plt.Axes, points: pd.DataFrame, highlighted: set[str], bars: bool, others_grey: bool) -> None:
    for r in points.itertuples():
        mine = r.solver in highlighted
        colour, marker = YOURS_STYLE if r.yours else style_of(r.solver_family)
        if others_grey and not mine:
            colour = "0.6"
        if bars and mine and math.isfinite(r.shortfall_ci_low) and math.isfinite(r.epb_ci_low_j):
            ax.errorbar(r.x, r.y, xerr=[[r.x - (1 - r.shortfall_ci_high)], [(1 - r.shortfall_ci_low) - r.x]],
                        yerr=[[r.y - r.epb_ci_low_j * 1e6], [r.epb_ci_high_j * 1e6 - r.y]], fmt="none",
                        ecolor=colour, elinewidth=0.8, alpha=0.6, zorder=2)
        ax.plot(r.x, r.y, marker=marker, color=colour, linestyle="none", zorder=3 if mine else 2,
                markersize=(9 if r.yours else 7) if mine else 4, markerfacecolor=colour if r.policy_trained else "none")


def _label_column(ax: plt.Axes, points: pd.DataFrame) -> None:
    """Names of ``points`` in a column right of the axes, spread so no two overlap, each joined to its point."""
    if points.empty:
        return
    y_lo, y_hi = ax.get_ylim()
    order = points.sort_values("y")
    frac = ((order["y"] - y_lo) / (y_hi - y_lo)).clip(0.02, 0.98).to_numpy(dtype=float, copy=True)
    gap = min(0.09, 0.96 / max(1, len(frac)))
    for i in range(1, len(frac)):
        frac[i] = max(frac[i], frac[i - 1] + gap)
    frac -= max(0.0, frac[-1] - 0.98)
    for r, f in zip(order.itertuples(), frac, strict=True):
        name = f"{r.label}\n{r.y:.2f}" if not r.yours else f"{r.label} (yours)\n{r.y:.2f}"
        ax.annotate(name, (r.x, r.y), xytext=(1.03, f), textcoords="axes fraction", fontsize=7, va="center",
                    annotation_clip=False, arrowprops={"arrowstyle": "-", "color": "0.5", "lw": 0.6})


def _tradeoff_legend(fig: plt.Figure, with_yours: bool, loc: str) -> None:
    """The key of the trade-off plots outside the axes (``loc``: ``outside upper center`` or ``… lower …``), as
    many columns as the figure's width holds."""
    handles = [plt.Line2D([], [], marker=m, color=c, linestyle="none", label=f"top {FAMILY_LABELS[f]}") for f, (c, m)
               in FAMILY_STYLE.items()]
    handles += [plt.Line2D([], [], marker="o", color="0.6", markersize=4, linestyle="none",
                           label="other solvers (grey)"),
                plt.Line2D([], [], marker="^", color="tab:orange", markerfacecolor="none", linestyle="none",
                           label="untrained / unknown policy")]
    if with_yours:
        handles.append(plt.Line2D([], [], marker="*", color="k", markersize=9, linestyle="none", label="yours"))
    handles += [plt.Line2D([], [], color="k", linestyle="--", label="certified bound (mean over instances)"),
                Patch(label=BELOW_BOUND, **BELOW_BOUND_STYLE)]
    ncol = max(2, min(4, int(fig.get_figwidth() / 2.8)))
    fig.legend(handles=handles, loc=loc, ncol=ncol, fontsize=7, frameon=False)


def plot_tradeoff(rows: pd.DataFrame, bound_j: float, highlighted: set[str], title: str, path: Path) -> None:
    """One family's trade-off: every solver as a point (demand met against energy per bit over all runs, coloured
    by solver family), the whole picture on the left with the zoomed region boxed, and on the right the zoom on the
    ``highlighted`` solvers (the top of each solver family, the user's own), named, with 95 % bootstrap bars.
    ``rows``: ``aggregate`` rows with ``label`` (the name to print) and ``yours`` columns."""
    points = _points(rows)
    fig, (whole, zoom) = plt.subplots(1, 2, figsize=(11, 4.8), width_ratios=(1, 1.25), layout="constrained")
    shown = points[points["solver"].isin(highlighted)]
    for ax in (whole, zoom):
        _draw_bound(ax, bound_j)
        _draw_points(ax, points, highlighted, bars=ax is zoom, others_grey=True)
        ax.tick_params(labelsize=8)
        ax.set_xlabel(TRADEOFF_X, fontsize=8)
    whole.set_ylabel(TRADEOFF_Y, fontsize=8)
    whole.set_title("every solver", fontsize=9)
    if not points.empty:
        whole.set_ylim(0.9 * min(points["y"].min(), bound_j * 1e6 if math.isfinite(bound_j) else math.inf),
                       1.05 * points["y"].max())
        whole.set_xlim(right=1.02)
    if not shown.empty:
        x0, x1, y0, y1 = _zoom_box(shown, bound_j)
        zoom.set(xlim=(x0, x1), ylim=(y0, y1))
        whole.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="k", linewidth=0.8, zorder=4))
        _label_column(zoom, shown)
    zoom.set_title("zoom on the top solvers (box on the left)", fontsize=9)
    fig.suptitle(title, fontsize=10)
    _tradeoff_legend(fig, bool(points["yours"].any()) if not points.empty else False, "outside lower center")
    save_figure(fig, path, REPORT_DPI)


def plot_tradeoff_grid(rows_by_family: Mapping[str, pd.DataFrame], bounds_j: Mapping[str, float],
                       highlighted: Mapping[str, set[str]], path: Path) -> None:
    """Small multiples, one panel per family, each zoomed on its top solvers (one per solver family: told apart by
    colour and marker, so no names), the other solvers as grey points."""
    families = sorted(rows_by_family)
    cols = min(4, len(families))
    nrows = math.ceil(len(families) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.8 * nrows + 0.9), squeeze=False,
                             layout="constrained")
    for ax, family in zip(axes.ravel(), families, strict=False):
        points = _points(rows_by_family[family])
        _draw_bound(ax, bounds_j[family])
        _draw_points(ax, points, highlighted[family], bars=False, others_grey=True)
        shown = points[points["solver"].isin(highlighted[family])]
        if not shown.empty:
            x0, x1, y0, y1 = _zoom_box(shown, bounds_j[family])
            ax.set(xlim=(x0, x1), ylim=(y0, y1))
        ax.set_title(family, fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(families):]:
        ax.set_visible(False)
    fig.supxlabel(TRADEOFF_X, fontsize=8)
    fig.supylabel(TRADEOFF_Y, fontsize=8)
    _tradeoff_legend(fig, any(_points(r)["yours"].any() for r in rows_by_family.values()), "outside upper center")
    save_figure(fig, path, REPORT_DPI)


# ---- performance profiles -----------------------------------------------------------------------------

def profile_lines(profile: pd.DataFrame, solver_families: Mapping[str, str]) -> list[tuple[str, str, str]]:
    """The solvers a profile figure draws: per solver family the ones with the largest area under their profile
    (as many as ``FAMILY_SHADES`` has shades; solvers never within the grid's largest tau left out), each with a
    colour and line style no other line of the panel has: ``[(solver, colour, linestyle)]``."""
    area = profile.mean(axis=1)
    lines = []
    for family, shades in FAMILY_SHADES.items():
        mine = [s for s in profile.index if solver_families.get(s) == family and area[s] > 0]
        best = sorted(mine, key=lambda s: (-area[s], s))[:len(shades)]
        lines += [(s, shades[i], LINESTYLES[i]) for i, s in enumerate(best)]
    return lines


def plot_profiles(profiles: Mapping[str, pd.DataFrame], solver_families: Mapping[str, str], problems: Mapping[str, int],
                  path: Path) -> None:
    """One panel per profile (title: its key, e.g. a family or ``all families``), tau on x, the share of problems
    within tau x the best C2-feasible plan on y; the legend of each panel sits below it, never over the lines."""
    names = list(profiles)
    cols = min(4, len(names))
    nrows = math.ceil(len(names) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(max(6.4, 3.6 * cols), 3.9 * nrows + (0.8 if cols == 1 else 0)),
                             squeeze=False, layout="constrained")
    for ax, name in zip(axes.ravel(), names, strict=False):
        profile = profiles[name]
        taus = np.asarray(profile.columns, dtype=float)
        lines = profile_lines(profile, solver_families)
        for solver, colour, linestyle in lines:
            ax.step(taus, profile.loc[solver].to_numpy(), where="post", color=colour, linestyle=linestyle, lw=1.4,
                    label=solver)
        if not lines:
            ax.text(0.5, 0.5, "no C2-feasible plan\non any instance", ha="center", va="center", fontsize=8,
                    transform=ax.transAxes)
        ax.set(xlim=(taus[0], taus[-1]), ylim=(-0.02, 1.02))
        ax.set_title(f"{name} ({problems[name]} instances)", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if lines:
            ax.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)
    for ax in axes.ravel()[len(names):]:
        ax.set_visible(False)
    fig.supxlabel("τ: energy per bit within τ × the best C2-feasible plan on the instance", fontsize=8)
    fig.supylabel("share of instances (infeasible runs never within)", fontsize=8)
    save_figure(fig, path, REPORT_DPI)


# ---- the paper's figures from traces ------------------------------------------------------------------

FIGURES: tuple[tuple[str, str], ...] = (
    ("trajectory_2d.png", "UAV 0's trajectory (top view) under each top solver"),
    ("trajectory_3d.png", "UAV 0's trajectory in 3-D"),
    ("cdf_throughput.png", "CDF over slots of the scheduled GT's throughput"),
    ("cdf_energy.png", "CDF over slots of the fleet's energy"),
    ("votes.png", "GT votes per slot and the scheduled GT (M16)"),
    ("ris_phases.png", "UAV 0's RIS phase recommendation at slot {slot}"),
    ("ma.png", "Movable-antenna position chosen by each UAV over time (M8)"),
)
"""The figures drawn per family, with their captions."""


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

    fig, axes = plt.subplots(1, n, figsize=(3.6 * n + 0.4, 4.0), squeeze=False, sharex=True, sharey=True,
                             layout="constrained")
    for ax, solver in zip(axes[0], solvers, strict=True):
        xy = np.asarray(traces[solver]["uav0_cells"]) * g.cell_m
        ax.scatter(gts[:, 0], gts[:, 1], marker="x", color="k", s=18, zorder=3)
        ax.scatter(*sc.ris.position_m[:2], marker="s", color="tab:purple", zorder=3)
        ax.plot(xy[:, 0], xy[:, 1], color=colour(solver), lw=1.3)
        ax.plot(*xy[0], marker="o", color=colour(solver), markersize=5)
        pad = 0.02 * max(g.nx, g.ny) * g.cell_m        # a path along the grid's edge stays visible
        ax.set(aspect="equal", xlim=(-pad, g.nx * g.cell_m + pad), ylim=(-pad, g.ny * g.cell_m + pad))
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=8)
        ax.tick_params(labelsize=7)
    fig.supxlabel("x (m)", fontsize=8)
    fig.supylabel("y (m)", fontsize=8)
    fig.suptitle(f"{family} instance {instance}: UAV 0 trajectory (dot: start), GTs (x), RIS (square)", fontsize=9)
    save_figure(fig, out_dir / "trajectory_2d.png", REPORT_DPI)

    fig = plt.figure(figsize=(3.8 * n + 0.4, 4.0), layout="constrained")
    for i, solver in enumerate(solvers):
        ax3 = fig.add_subplot(1, n, i + 1, projection="3d")
        xy = np.asarray(traces[solver]["uav0_cells"]) * g.cell_m
        z = np.asarray(traces[solver]["uav0_levels"]) * g.level_m
        ax3.plot(xy[:, 0], xy[:, 1], z, color=colour(solver), lw=1.2)
        ax3.scatter(gts[:, 0], gts[:, 1], np.zeros(len(gts)), marker="x", color="k", s=12)
        ax3.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=8)
        ax3.set_xlabel("x (m)", fontsize=7)
        ax3.set_ylabel("y (m)", fontsize=7)
        ax3.set_zlabel("altitude (m)", fontsize=7)
        ax3.tick_params(labelsize=6)
    fig.suptitle(f"{family} instance {instance}: UAV 0 trajectory (3-D)", fontsize=9)
    save_figure(fig, out_dir / "trajectory_3d.png", REPORT_DPI)

    for key, unit, scale, name, what in (
            ("served_rate_bps", "throughput of the scheduled GT (Mbit/s)", 1e-6, "cdf_throughput.png",
             "the scheduled GT's throughput"),
            ("slot_energy_j", "fleet energy per slot (J)", 1.0, "cdf_energy.png", "the fleet's energy per slot")):
        fig, ax = plt.subplots(figsize=(6, 4.2), layout="constrained")
        for solver in solvers:
            values = np.sort(np.asarray(traces[solver][key]) * scale)
            ax.step(values, np.arange(1, len(values) + 1) / len(values), where="post", color=colour(solver),
                    label=solver)
        ax.set(xlabel=unit, ylabel="fraction of slots", title=f"{family} instance {instance}: CDF of {what}")
        fig.legend(loc="outside lower center", ncol=max(1, n), fontsize=7, frameon=False)
        save_figure(fig, out_dir / name, REPORT_DPI)

    fig, axes = plt.subplots(n, 1, figsize=(7, 1.7 * n + 0.8), sharex=True, squeeze=False, layout="constrained")
    for ax, solver in zip(axes[:, 0], solvers, strict=True):
        votes = np.asarray(traces[solver]["votes"])
        slots = np.repeat(np.arange(1, votes.shape[0] + 1), votes.shape[1])
        ax.scatter(slots, votes.ravel(), s=2, color="0.6", alpha=0.5, rasterized=True)
        ax.plot(np.arange(1, votes.shape[0] + 1), traces[solver]["served_gt"], color="tab:red", lw=1)
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=8, loc="left")
        ax.set_ylabel("GT", fontsize=7)
        ax.tick_params(labelsize=7)
    axes[-1, 0].set_xlabel("slot n", fontsize=8)
    fig.suptitle(f"{family} instance {instance}: GT votes of the UAVs (grey) and the scheduled GT (red)", fontsize=9)
    save_figure(fig, out_dir / "votes.png", REPORT_DPI)

    fig, axes = plt.subplots(1, n, figsize=(2.6 * n + 1.0, 3.0), squeeze=False, layout="constrained")
    im = None
    for ax, solver in zip(axes[0], solvers, strict=True):
        phases = np.asarray(traces[solver]["uav0_phases"]).reshape(sc.ris.rows, sc.ris.cols)
        im = ax.imshow(phases.T, origin="lower", cmap="twilight", vmin=-math.pi, vmax=math.pi,
                       interpolation="nearest")
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="rad")
    slot = next(iter(traces.values()))["phase_slot"]
    fig.suptitle(f"{family}: UAV 0's RIS phases at slot {slot} (x right, y up)", fontsize=9)
    save_figure(fig, out_dir / "ris_phases.png", REPORT_DPI)

    fig, axes = plt.subplots(n, 1, figsize=(7, 1.4 * n + 0.8), sharex=True, squeeze=False, layout="constrained")
    for ax, solver in zip(axes[:, 0], solvers, strict=True):
        ma = np.asarray(traces[solver]["ma"]).T
        im = ax.imshow(ma, aspect="auto", cmap="viridis", vmin=0, vmax=sc.num_ma_positions - 1,
                       interpolation="nearest")
        ax.set_title(_panel_title(solver, solver_families.get(solver, "")), fontsize=8, loc="left")
        ax.set_ylabel("UAV", fontsize=7)
        ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes.ravel().tolist(), label="MA position index")
    axes[-1, 0].set_xlabel("slot n", fontsize=8)
    fig.suptitle(f"{family} instance {instance}: movable-antenna position per UAV and slot", fontsize=9)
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


def plot_sizes(rows: pd.DataFrame, path: Path) -> None:
    """Demand met (%, mean over runs of 1 − the relative shortfall) against J, one line per solver family through
    its first-ranked solver at each size (``rows``: ``sagin_bench.findings.size_rows``), each point named, filled
    where every run was C2-feasible; a size where the family did not finish is an x in a band below 0 %."""
    from matplotlib.ticker import NullLocator, ScalarFormatter

    fig, ax = plt.subplots(figsize=(10, 5.2), layout="constrained")
    offsets = {"heuristic": 11, "model-based": 0, "marl": -11}      # points level at 100 % keep apart names
    for kind, group in rows.sort_values("uavs").groupby("solver_family", sort=False):
        colour, marker = style_of(str(kind))
        done = group[~group["dnf"]]
        met = 100 * (1 - done["shortfall_mean"])
        ax.plot(done["uavs"], met, color=colour, linewidth=1.4, label=FAMILY_LABELS.get(str(kind), str(kind)))
        for r, y in zip(done.itertuples(), met, strict=True):
            ax.plot(r.uavs, y, marker=marker, color=colour, markersize=8,
                    markerfacecolor=colour if r.feasible_share == 1 else "white")
            ax.annotate(r.solver, (r.uavs, y), xytext=(8, offsets.get(str(kind), 0)), textcoords="offset points",
                        ha="left", va="center", fontsize=9, color=colour)
        for r in group[group["dnf"]].itertuples():
            ax.plot(r.uavs, DNF_Y, marker="x", color=colour, markersize=9, markeredgewidth=2)
            ax.annotate(r.solver, (r.uavs, DNF_Y), xytext=(8, 0), textcoords="offset points", ha="left",
                        va="center", fontsize=9, color=colour)
    ax.axhspan(DNF_Y - 6, -2, color="0.93", zorder=0)
    ax.annotate("did not finish", (0.005, DNF_Y), xycoords=("axes fraction", "data"), va="center", fontsize=9,
                color="0.3")
    ax.set_xscale("log", base=2)
    ax.set_xticks(sorted(rows["uavs"].unique()))
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_locator(NullLocator())
    ax.set(ylim=(DNF_Y - 6, 110), yticks=range(0, 101, 20), xlim=(min(rows["uavs"]) / 1.3, max(rows["uavs"]) * 1.9))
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
