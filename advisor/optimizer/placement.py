"""Where each job may run: the fleet expanded over candidate sites, and the sites' capacities.

A job of schema v2 may list candidate ``sites``; the optimiser then chooses one (job, site)
*column* per job together with its schedule and size. Each column is the job as if requested at
that site: its swing through the site's efficiency and its coupling to every mode (the site's
area participation, or the network's response at the site's bus), so the physics of a column
is the physics of an ordinary job (:class:`advisor.coefficients.Study` of the
:attr:`Placement.expanded` case). This module knows the columns and the capacity rows; it
computes no physics.

Capacity rows, for a site ``s`` with ``capacity_gpus`` :math:`G_s` or ``capacity_mw``
:math:`M_s` and ``base_load_mw`` :math:`B_s`,

.. math::

    \\sum_{x \\text{ at } s} m_x \\le G_s, \\qquad
    \\sum_{x \\text{ at } s} m_x\\, \\frac{P_{\\mathrm{TDP}, j(x)}}{\\eta_s} \\le M_s - B_s,

the second the grid-side peak power (every GPU in its compute phase, through the site's
power-chain efficiency). They are handed to the programme as rows of the same form as the
deviation rows, ``sum_x C_rx m_x <= limit`` (:class:`advisor.optimizer.discrete.Programme`),
scaled so that ``limit`` stands for the capacity: the GPU row's coefficient is
``limit / (G_s + 1/2)``, so that every whole number of GPUs up to :math:`G_s` meets it by half
a GPU and :math:`G_s + 1` breaks it by half a GPU, whatever the programme's own margins
(``ROW_MARGIN``, ``FIT_RTOL``: parts in 1e9 of the row); the power row's is
``limit P / (eta (M_s - B_s))`` (a part in 1e9 of the capacity, 0.1 W of 110 MW, is the
programme's margin there). A site whose base load leaves no room takes no GPU: its columns'
sizes are bounded to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..case import Case

__all__ = [
    "Placement",
    "capacity_use",
    "placed_case",
    "placement",
]


@dataclass(frozen=True)
class Placement:
    """Every (job, candidate site) pair of a case, as the columns of an expanded fleet.

    Attributes
    ----------
    case : Case
        The case as requested.
    expanded : Case
        The case with one job per column, at the column's site (not validated again: job names
        repeat, one per candidate site).
    owner : numpy.ndarray of int
        The job of each column, shape (V,).
    site : tuple of str
        The site of each column, length V.
    requested : numpy.ndarray of bool
        Whether the column is its job at its requested site, shape (V,).
    """

    case: Case
    expanded: Case
    owner: NDArray
    site: tuple[str, ...]
    requested: NDArray

    @property
    def moves(self) -> bool:
        """Whether any job has a site to move to."""
        return bool(self.owner.size > len(self.case.jobs))

    @property
    def capacities(self) -> bool:
        """Whether any site has a capacity."""
        return any(
            s.capacity_gpus is not None or s.capacity_mw is not None
            for s in self.case.sites.values()
        )

    def columns_of(self, j: int) -> NDArray:
        """The columns of job ``j``, its requested site first."""
        return np.flatnonzero(self.owner == j)


def placement(case: Case) -> Placement:
    """The columns of a case: each job at each of its candidate sites (requested first)."""
    jobs, owner, site, requested = [], [], [], []
    for j, job in enumerate(case.jobs):
        for s in job.candidate_sites:
            jobs.append(job if s == job.site else job.model_copy(update={"site": s}))
            owner.append(j)
            site.append(s)
            requested.append(s == job.site)
    expanded = case if len(jobs) == len(case.jobs) else case.model_copy(update={"jobs": jobs})
    if expanded is not case:
        expanded._source = case.source
    return Placement(
        case, expanded, np.array(owner, dtype=int), tuple(site), np.array(requested, dtype=bool)
    )


def capacity_rows(
    pl: Placement, column: NDArray, limit_hz: float
) -> tuple[NDArray, list[tuple[str, str]], NDArray]:
    """The capacity rows over options whose columns are ``column`` (module doc).

    Parameters
    ----------
    pl : Placement
        The columns.
    column : numpy.ndarray of int
        The column of each option, shape (X,).
    limit_hz : float
        The programme's right-hand side, which each row is scaled to [Hz].

    Returns
    -------
    rows : numpy.ndarray
        Shape (C, X), in units where ``limit_hz`` is the capacity.
    names : list of (str, str)
        ``("capacity_gpus" | "capacity_mw", site)`` of each row.
    closed : numpy.ndarray of bool
        Per option: its site's base load leaves no room for a GPU (size bounded to 0).
    """
    case = pl.case
    site_of = np.array(pl.site, dtype=object)[column]
    tdp = np.array([case.gpu(job.gpu_model).tdp_w for job in case.jobs])[pl.owner[column]]
    rows, names = [], []
    closed = np.zeros(column.size, dtype=bool)
    for name, spec in case.sites.items():
        at = site_of == name
        if not at.any():
            continue
        if spec.capacity_gpus is not None:
            rows.append(np.where(at, limit_hz / (spec.capacity_gpus + 0.5), 0.0))
            names.append(("capacity_gpus", name))
        if spec.capacity_mw is not None:
            room_w = 1e6 * (spec.capacity_mw - (spec.base_load_mw or 0.0))
            if room_w <= 0:
                closed |= at
                continue
            rows.append(np.where(at, limit_hz * tdp / (spec.efficiency * room_w), 0.0))
            names.append(("capacity_mw", name))
    if not rows:
        return np.zeros((0, column.size)), [], closed
    return np.array(rows), names, closed


def site_power_w(case: Case, sites: list[str], gpus: NDArray) -> dict[str, float]:
    """Grid-side peak power of the jobs at each site, every GPU computing [W]."""
    out = dict.fromkeys(case.sites, 0.0)
    for job, s, n in zip(case.jobs, sites, gpus, strict=True):
        out[s] += float(n) * case.gpu(job.gpu_model).tdp_w / case.sites[s].efficiency
    return out


def capacity_use(case: Case, sites: list[str] | None = None, gpus=None) -> list[dict]:
    """Each site's use against its capacities: GPUs, MW (base load included) and shares.

    Parameters
    ----------
    case : Case
        The case.
    sites, gpus : optional
        Each job's site and size (default: as requested).

    Returns
    -------
    list of dict
        Per site: ``site``, ``gpus``, ``capacity_gpus``, ``gpu_share``, ``peak_mw`` (its jobs'
        grid-side peak power plus ``base_load_mw``), ``capacity_mw``, ``mw_share`` and
        ``within`` (no capacity broken); shares and capacities None where not given.
    """
    sites = [j.site for j in case.jobs] if sites is None else list(sites)
    gpus = np.array([j.gpus for j in case.jobs] if gpus is None else gpus, dtype=float)
    power = site_power_w(case, sites, gpus)
    out = []
    for name, spec in case.sites.items():
        n = float(sum(g for s, g in zip(sites, gpus, strict=True) if s == name))
        mw = power[name] / 1e6 + (spec.base_load_mw or 0.0)
        gpu_share = None if spec.capacity_gpus is None else n / spec.capacity_gpus
        mw_share = None if spec.capacity_mw is None else mw / spec.capacity_mw
        within = (spec.capacity_gpus is None or n <= spec.capacity_gpus) and (
            spec.capacity_mw is None or mw <= spec.capacity_mw
        )
        out.append(
            {
                "site": name,
                "gpus": int(n),
                "capacity_gpus": spec.capacity_gpus,
                "gpu_share": gpu_share,
                "peak_mw": mw,
                "capacity_mw": spec.capacity_mw,
                "mw_share": mw_share,
                "within": bool(within),
            }
        )
    return out


def placed_case(case: Case, sites: list[str]) -> Case:
    """The case with each job requested at its given site (candidates dropped), validated."""
    from ..case import case_from_dict

    data = case.model_dump()
    for job, s in zip(data["jobs"], sites, strict=True):
        job["site"] = s
        job["sites"] = None
    return case_from_dict(data, case.source)
