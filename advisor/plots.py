"""Figures: the resonance map (paper Fig. 3), the floor chart (Fig. 5), the response (Fig. 4).

Each function draws on a new matplotlib figure and returns it; :func:`save` writes PNG or SVG.
They only draw what the library computed (the coefficient tensor, the danger bands, the
simulation): no physics here.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib import ticker
from matplotlib.figure import Figure

from .case import Case, load_case
from .coefficients import Study
from .criterion import (
    job_danger_bands,
    n_star_gpus,
    n_star_min,
    rule_deviation_per_gpu_hz,
    study_scan_grid_s,
)
from .errors import CaseError
from .forcing import harmonic_amplitude_w

__all__ = [
    "KINDS",
    "floor_chart",
    "placement_figure",
    "resonance_map",
    "response",
    "save",
    "sweep_figure",
    "validation_figure",
]

KINDS = ("map", "floor", "response")
_STYLE = {"figure.dpi": 110, "font.size": 10, "axes.grid": True, "grid.alpha": 0.3}


def _nice_ticks(lo: float, hi: float) -> list[float]:
    """The 1-2-5 ticks (1, 2, 5, 10, 20, ...) within [lo, hi], and 1.5, 3, 7 when fewer than
    four of them fall inside."""
    if not (lo > 0 and hi > lo):
        return []
    decades = range(int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi))) + 1)
    for mantissas in ((1, 2, 5), (1, 1.5, 2, 3, 5, 7)):
        ticks = [m * 10.0**d for d in decades for m in mantissas]
        inside = [t for t in ticks if lo * (1 - 1e-9) <= t <= hi * (1 + 1e-9)]
        if len(inside) >= 4:
            break
    return inside


def _gpus_label(v: float, _pos=None) -> str:
    """A number of GPUs for a tick: 500, 20k, 1.5M."""
    if v >= 1e6:
        return f"{v / 1e6:g}M"
    if v >= 1e3:
        return f"{v / 1e3:g}k"
    return f"{v:g}"


def log_ticks(axis, lo: float, hi: float, fmt=None) -> None:
    """Label a log axis at readable ticks (1, 2, 5, 10, ... within [lo, hi]); no minor labels.

    ``axis`` is ``ax.xaxis`` or ``ax.yaxis``; ``fmt`` formats a tick value (default ``%g``).
    """
    ticks = _nice_ticks(lo, hi)
    if not ticks:
        return
    axis.set_major_locator(ticker.FixedLocator(ticks))
    axis.set_major_formatter(ticker.FuncFormatter(fmt or (lambda v, _pos=None: f"{v:g}")))
    axis.set_minor_formatter(ticker.NullFormatter())


def resonance_map(case: str | Path | Case, plan=None, max_jobs: int = 6) -> Figure:
    """N*(T_iter) of each job on each mode: the fundamental (eq. 8) and the case's rule.

    The worst observed area is taken at every period. Danger bands at the requested size are
    shaded; the request is marked, and the plan's (T, N) too when an optimiser result is given.
    """
    case = load_case(case)
    study = Study.from_case(case)
    scan = study_scan_grid_s(study)
    periods = np.geomspace(scan[0], scan[-1], 4000)
    _, c = study.coefficients(iteration_period_s=periods[:, None, None, None])
    fund = n_star_gpus(study.limit_hz, c[..., 0]).min(axis=2)  # (P, K, J) worst area
    rule = n_star_gpus(study.limit_hz, rule_deviation_per_gpu_hz(c, study.rule)).min(axis=2)
    bands = job_danger_bands(study)
    k, o, j, _ = study.shape
    jobs = list(range(min(j, max_jobs)))
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(
            len(jobs), 1, figsize=(10.0, 3.2 * len(jobs) + 0.6), squeeze=False, sharex=True
        )
        for ax, jj in zip(axes[:, 0], jobs, strict=True):
            job = case.jobs[jj]
            for m, mode in enumerate(study.grid.mode_names):
                (line,) = ax.plot(periods, rule[:, m, jj], lw=1.6, label=f"{mode} ({case.rule})")
                ax.plot(
                    periods,
                    fund[:, m, jj],
                    lw=0.9,
                    ls="--",
                    color=line.get_color(),
                    label=f"{mode} (fundamental)",
                )
                for oo in range(o):
                    for lo, hi in bands[np.ravel_multi_index((m, oo, jj), (k, o, j))]:
                        ax.axvspan(lo, hi, color=line.get_color(), alpha=0.12, lw=0)
            ax.plot(job.requested_period_s, job.gpus, "o", color="k", label="request")
            if plan is not None and not plan.plan.empty:
                row = plan.plan.iloc[jj]
                ax.plot(
                    row.iteration_period_s,
                    max(row.n_gpu, 1),
                    "D",
                    mfc="none",
                    color="k",
                    label="plan",
                )
            ax.set_yscale("log")
            ax.set_xscale("log")
            ax.set_xlim(scan[0], scan[-1])
            lo_y, hi_y = ax.get_ylim()
            log_ticks(ax.yaxis, lo_y, hi_y, _gpus_label)
            ax.set_ylabel("largest safe cluster N* [GPUs]")
            ax.set_title(
                f"{job.name}: {job.gpus:,} {job.gpu_model} at duty "
                f"{job.requested_duty:.2f}, site {job.site}",
                fontsize=10,
            )
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        for ax in axes[:, 0]:
            log_ticks(ax.xaxis, scan[0], scan[-1])
            ax.tick_params(axis="x", labelbottom=True)
        axes[-1, 0].set_xlabel("iteration period T_iter [s]")
        axes[0, 0].set_title(
            f"Resonance map: {case.name} (limit {case.max_deviation_mhz:g} mHz; shaded: danger "
            f"bands)\n{axes[0, 0].get_title()}",
            fontsize=10,
        )
        fig.tight_layout()
    return fig


def floor_chart(case: str | Path | Case) -> Figure:
    """Contours of the resonant floor N*_min (eq. 9) over (f_k, ζ_k) at the case's energy.

    Uses the first mode's E_eq, the first job's site and amplitude and the first observed area
    it reaches (paper Fig. 5); the case's modes are marked.
    """
    case = load_case(case)
    study = Study.from_case(case)
    g, fl = study.grid, study.fleet
    b_in = g.participation[0, fl.area_index[0]]
    reached = [o for o in study.observed if g.participation[0, o] != 0]
    b_obs = g.participation[0, reached[0]] if reached else 0.0
    a = float(harmonic_amplitude_w(1, fl.duty[0], fl.swing_w[0]))
    fk = np.linspace(0.1, 1.0, 200)
    zeta = np.linspace(0.01, 0.2, 200)
    ff, zz = np.meshgrid(fk, zeta)
    floor = n_star_min(
        ff, zz, g.equivalent_energy_j[0], b_in, b_obs, a, study.limit_hz, g.nominal_frequency_hz
    )
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(6.5, 4.8))
        levels = np.array([10, 20, 50, 100, 200, 500, 1000, 2000]) * 1e3
        cs = ax.contour(ff, zz, floor, levels=levels, colors="k", linewidths=0.8)
        ax.clabel(cs, fmt=lambda v: f"{v / 1e3:g}k", fontsize=8)
        ax.contourf(ff, zz, np.log10(floor), levels=30, cmap="viridis", alpha=0.6)
        if g.uncertain:  # the box of an uncertain mode
            (f_lo, f_hi), (z_lo, z_hi) = g.frequency_bounds_hz[0], g.damping_bounds[0]
            ax.add_patch(
                plt.Rectangle((f_lo, z_lo), f_hi - f_lo, z_hi - z_lo, fill=False, ec="r", lw=1.2)
            )
        ax.plot(g.frequency_hz[0], g.damping_ratio[0], "r*", ms=10, label=f"mode {g.mode_names[0]}")
        ax.set_xlabel("modal frequency f_k [Hz]")
        ax.set_ylabel("damping ratio ζ_k [-]")
        area = g.area_names[reached[0]] if reached else "-"
        ax.set_title(
            f"Resonant floor N*_min [GPUs] of mode {g.mode_names[0]} "
            f"(E_eq {g.equivalent_energy_j[0] / 1e9:.2f} GW s)\nfor job {case.jobs[0].name} "
            f"(a = {a:.0f} W/GPU) observed at {area}, limit {case.max_deviation_mhz:g} mHz",
            fontsize=9,
        )
        ax.legend(fontsize=8)
        fig.tight_layout()
    return fig


def response(
    case: str | Path | Case,
    duration_s: float | None = None,
    plan: bool = True,
    points: int = 20_000,
    planned: Case | None = None,
):
    """The simulated deviation at the binding mode and area: the request against the plan.

    ``planned`` is the planned case if it is at hand (:func:`advisor.simulate.planned_case`).
    """
    from .simulate import simulate

    case = load_case(case)
    req = simulate(case, duration_s=duration_s)
    worst = req.results.sort_values("peak_mhz", ascending=False).iloc[0]
    mode, area = worst["mode"], worst["area"]
    t = np.linspace(0.0, req.duration_s, points)
    with plt.rc_context(_STYLE):
        fig, ax = plt.subplots(figsize=(9.0, 3.8))
        ax.plot(t, req.deviation_mhz(mode, area, t), lw=0.8, label="request")
        if plan:
            try:
                run = (
                    simulate(planned, duration_s=req.duration_s)
                    if planned is not None
                    else simulate(case, duration_s=req.duration_s, plan=True)
                )
            except ValueError:  # no plan to draw
                run = None
            if run is not None:
                ax.plot(t, run.deviation_mhz(mode, area, t), lw=0.8, label="plan")
        lim = case.max_deviation_mhz
        ax.axhline(lim, color="r", ls="--", lw=0.8, label=f"±{lim:g} mHz limit")
        ax.axhline(-lim, color="r", ls="--", lw=0.8)
        ax.set_xlabel("time since the jobs start [s]")
        ax.set_ylabel(f"Δf at {area} [mHz]")
        ax.set_title(f"{case.name}: mode {mode}, observed at {area}", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
        fig.tight_layout()
    return fig


def validation_figure(result, title: str = "", limit_mhz: float | None = None) -> Figure:
    """Simulated deviation (markers) against both linear screens (lines) over T_iter.

    One row per job of an :class:`advisor.network.validate.Validation`; its columns are the
    job's own bus (when observed) and the centres of inertia that have a two-area figure.
    """
    summary, curves = result.summary, result.curves
    jobs = list(dict.fromkeys(summary["job"]))
    with_two = [o for o, a in result.outputs.items() if a is not None and o.startswith("area ")]
    panels = []
    for job in jobs:
        bus = summary.loc[summary["job"] == job, "bus"].iloc[0]
        own = [f"bus {bus}"] if f"bus {bus}" in set(summary["output"]) else []
        panels.append(own + with_two)
    cols = max(len(p) for p in panels)
    lo, hi = curves["iteration_period_s"].min(), curves["iteration_period_s"].max()
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(
            len(jobs), cols, figsize=(4.2 * cols, 3.0 * len(jobs) + 0.8), squeeze=False
        )
        for r, (job, outs) in enumerate(zip(jobs, panels, strict=True)):
            for c in range(cols):
                ax = axes[r, c]
                if c >= len(outs):
                    ax.set_visible(False)
                    continue
                out = outs[c]
                cv = curves[(curves["job"] == job) & (curves["output"] == out)]
                sm = summary[(summary["job"] == job) & (summary["output"] == out)]
                # a curve of one period is a point: draw it as a marker, or it is not seen
                point = len(cv) < 2
                ax.plot(
                    cv["iteration_period_s"], cv["network_mhz"], lw=1.6, label="network",
                    marker="s" if point else None, ms=5,
                )  # fmt: skip
                if cv["two_area_mhz"].notna().any():
                    ax.plot(
                        cv["iteration_period_s"], cv["two_area_mhz"], "--", lw=1.2,
                        label="two-area", marker="^" if point else None, ms=5,
                    )  # fmt: skip
                ax.plot(
                    sm["iteration_period_s"], sm["simulated_mhz"], "o", ms=4, label="simulation"
                )
                if limit_mhz is not None and sm["simulated_mhz"].max() > 0.5 * limit_mhz:
                    ax.axhline(limit_mhz, color="k", lw=0.8, ls=":")
                ax.set_xscale("log")
                log_ticks(ax.xaxis, lo, hi)
                ax.minorticks_off()
                ax.set_title(f"{job}: {out}", fontsize=9)
                ax.set_xlabel("T_iter [s]")
                if c == 0:
                    ax.set_ylabel("deviation [mHz]")
                if r == 0 and c == 0:
                    ax.legend(fontsize=8)
        if title:
            fig.suptitle(title, fontsize=10)
        fig.tight_layout()
    return fig


def sweep_figure(result, maps: dict, limit_mhz: float, plans=None) -> Figure:
    """A sweep at a glance: N* of each job over hour × T_iter (heatmaps, ``maps``: job ->
    :func:`advisor.sweep.n_star_map` with the job's requested size marked as a contour), the
    distribution of the fleet's margin, and the hours in violation of each job; with ``plans``
    (:class:`advisor.sweep.SweepPlans`), the optimiser's plan value per hour as a share of
    the request's."""
    from matplotlib.colors import LogNorm

    jobs = list(maps)
    rows = len(jobs) + 1 + (plans is not None)
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(rows, 1, figsize=(9.0, 2.6 * rows + 0.8), squeeze=False)
        for ax, job in zip(axes[: len(jobs), 0], jobs, strict=True):
            hours, periods, n_star, size = maps[job]
            finite = np.isfinite(n_star)
            shown = np.where(finite, n_star, np.nan)
            vmin = float(np.nanmin(shown)) if finite.any() else 1.0
            vmax = float(np.nanmax(shown)) if finite.any() else 10.0
            mesh = ax.pcolormesh(
                periods, hours, shown, shading="nearest", norm=LogNorm(vmin, max(vmax, vmin * 1.01))
            )
            if finite.any() and np.nanmin(shown) < size < np.nanmax(shown):
                ax.contour(periods, hours, shown, levels=[size], colors="w", linewidths=0.8)
            ax.set_xscale("log")
            log_ticks(ax.xaxis, float(np.min(periods)), float(np.max(periods)))
            ax.set_ylabel("hour")
            ax.set_title(
                f"{job}: N* over hour and T_iter (white: its {size:,.0f} GPUs)", fontsize=9
            )
            fig.colorbar(mesh, ax=ax, label="N* [GPUs]")
        ax = axes[len(jobs), 0]
        ax.hist(result.fleet["margin_mhz"].dropna(), bins=60, color="C0")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_xlabel(f"fleet margin to the {limit_mhz:g} mHz limit [mHz]")
        ax.set_ylabel("hours")
        late = ", ".join(
            f"{r.job} {r.hours_in_violation:,}" for r in result.summary.itertuples(index=False)
        )
        ax.set_title(f"hours in violation: {late}", fontsize=9)
        if jobs:
            axes[len(jobs) - 1, 0].set_xlabel("T_iter [s]")
        if plans is not None:
            ax = axes[-1, 0]
            h = plans.hours
            solved = h["solved"].to_numpy(bool)
            share = h["value_share"].astype(float)
            ax.plot(h["hour"][~solved], share[~solved], ".", ms=3, color="C2", label="request fits")
            ax.plot(h["hour"][solved], share[solved], ".", ms=3, color="C3", label="optimised")
            none = share.isna().to_numpy()
            if none.any():  # infeasible or lost hours, at the foot of the panel
                ax.plot(h["hour"][none], np.full(none.sum(), 0.03), "x", ms=4, color="k",
                        transform=ax.get_xaxis_transform(), label="no plan")  # fmt: skip
            ax.set_xlabel("hour")
            ax.set_ylabel("plan value / request")
            ax.set_title("the optimiser's plan value per hour", fontsize=9)
            ax.legend(fontsize=8, loc="lower right")
        fig.tight_layout()
    return fig


def placement_figure(
    requested: list[dict], planned: list[dict], jobs: list[dict], title: str = ""
) -> Figure:
    """Each site's load against its capacities, requested and planned, and where each job went.

    Parameters
    ----------
    requested, planned : list of dict
        Each site's use as requested and as planned
        (:func:`advisor.optimizer.placement.capacity_use` rows: ``gpus`` [GPUs], ``peak_mw``
        [MW] with base load, ``capacity_gpus``, ``capacity_mw``), in the same site order.
    jobs : list of dict
        Per job: ``job``, ``requested_site``, ``site`` (planned), ``candidate_sites`` (list),
        ``requested_gpus`` and ``n_gpu`` (planned) [GPUs].
    title : str
        The figure's title.

    Returns
    -------
    matplotlib.figure.Figure
        Three panels: GPUs per site, peak MW per site (bars: request and plan; black ticks: the
        capacities), and jobs × sites (open circle: requested, filled: planned, arrow: a move).
    """
    sites = [r["site"] for r in requested]
    y = np.arange(len(sites))
    h = 0.38
    with plt.rc_context(_STYLE):
        fig, axes = plt.subplots(
            1,
            3,
            figsize=(11.0, max(3.2, 0.5 * max(len(sites), len(jobs)) + 1.6)),
            gridspec_kw={"width_ratios": [1.0, 1.0, 1.2]},
        )
        for ax, key, cap, unit in (
            (axes[0], "gpus", "capacity_gpus", "GPUs"),
            (axes[1], "peak_mw", "capacity_mw", "MW, peak with base load"),
        ):
            ax.barh(y - h / 2, [r[key] for r in requested], h, color="0.7", label="requested")
            ax.barh(y + h / 2, [r[key] for r in planned], h, color="C0", label="planned")
            caps = [(i, r[cap]) for i, r in enumerate(requested) if r[cap] is not None]
            if caps:
                ax.plot([c for _, c in caps], [i for i, _ in caps], "|", color="k", ms=22,
                        mew=2.0, label="capacity")  # fmt: skip
            ax.set_yticks(y, sites)
            ax.invert_yaxis()
            ax.set_xlim(left=0.0)
            ax.set_xlabel(unit)
            ax.grid(axis="y", visible=False)
        axes[0].xaxis.set_major_formatter(ticker.FuncFormatter(_gpus_label))
        axes[0].set_title("GPUs per site", fontsize=10)
        axes[1].set_title("grid-side peak power per site", fontsize=10)
        axes[1].tick_params(axis="y", labelleft=False)
        handles, labels = axes[0].get_legend_handles_labels()
        ax = axes[2]
        col = {s: i for i, s in enumerate(sites)}
        for j, job in enumerate(jobs):
            xs = [col[s] for s in job["candidate_sites"]]
            ax.plot(xs, [j] * len(xs), "o", color="0.85", ms=5, zorder=1)
            a, b = col[job["requested_site"]], col[job["site"]]
            if a != b:
                ax.annotate("", xy=(b, j), xytext=(a, j), zorder=2,
                            arrowprops={"arrowstyle": "->", "color": "C3", "lw": 1.4})  # fmt: skip
            ax.plot(a, j, "o", mfc="none", mec="k", ms=11, zorder=3)
            if job["n_gpu"] > 0:
                ax.plot(b, j, "o", color="C0", ms=7, zorder=4)
            size = (
                f"{job['n_gpu']:,d} of {job['requested_gpus']:,d}" if job["n_gpu"] else "deferred"
            )
            ax.annotate(size, (b, j),
                        xytext=(0, 9), textcoords="offset points", ha="center",
                        fontsize=7)  # fmt: skip
        ax.set_xticks(np.arange(len(sites)), sites)
        ax.set_yticks(np.arange(len(jobs)), [job["job"] for job in jobs])
        ax.set_xlim(-0.5, len(sites) - 0.5)
        ax.set_ylim(len(jobs) - 0.4, -0.7)
        ax.set_title("where each job went (○ requested, ● planned)", fontsize=10)
        ax.grid(visible=False)
        if title:
            fig.suptitle(title, fontsize=10)
        fig.tight_layout(rect=(0.0, 0.07, 1.0, 1.0))
        fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8,
                   bbox_to_anchor=(0.36, 0.0), frameon=False)  # fmt: skip
    return fig


def save(fig: Figure, out: str | Path) -> Path:
    """Write a figure to ``out`` (.png or .svg) and close it."""
    out = Path(out)
    if out.suffix.lower() not in (".png", ".svg"):
        msg = f"{out}: the figure must be a .png or .svg file"
        raise ValueError(msg)
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():  # a mistyped path must not leave folders behind
        plt.close(fig)
        raise CaseError.single(str(out), "", "no such folder to write into", str(folder))
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out
