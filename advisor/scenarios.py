r"""Scenario tables: operating points of the grid, one row per hour (or draw).

Modal frequency, damping and inertia move with dispatch, load and the share of inverter-based
generation. A scenario table gives, per row, any of

- ``hour``: the row's label (required; unique),
- ``<mode>.frequency_hz`` and ``<mode>.damping_ratio`` for a mode of the case,
- ``<area>.kinetic_energy_gws`` for an area of the case,

and every quantity a table leaves out is the case's. Read from CSV or Parquet
(:func:`read_scenarios`) or made by a generator: :func:`inertia_decline` (a share of the
synchronous inertia replaced per step, the modes' frequencies rising as
:math:`f \propto E_\mathrm{eq}^{-1/2}` at fixed synchronising power) and :func:`monte_carlo`
(lognormal draws of damping and frequency about the case's values, seeded).

Inside, a :class:`Scenarios` holds the arrays in SI: frequencies (S, K) [Hz], damping ratios
(S, K) [-], kinetic energies (S, A) [J].
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .case import Case
from .errors import CaseError, Problem
from .grid import GWS_TO_J, group_masks, participations_from_groups

__all__ = ["Scenarios", "inertia_decline", "monte_carlo", "read_scenarios"]

MODE_FIELDS = ("frequency_hz", "damping_ratio")
AREA_FIELDS = ("kinetic_energy_gws",)


@dataclass(frozen=True)
class Scenarios:
    """Operating points of a case's grid, as arrays (length S), SI units.

    Attributes
    ----------
    hours : numpy.ndarray
        Each scenario's label (hour of the year, or draw number), shape (S,).
    frequency_hz : numpy.ndarray
        Modal frequencies, shape (S, K) [Hz].
    damping_ratio : numpy.ndarray
        Modal damping ratios, shape (S, K) [-].
    kinetic_energy_j : numpy.ndarray
        Kinetic energy of each area, shape (S, A) [J].
    mode_names, area_names : tuple of str
        The case's modes (K) and areas (A), in its order.
    source : str
        Where the table came from (a file, or the generator and its settings).
    """

    hours: NDArray
    frequency_hz: NDArray
    damping_ratio: NDArray
    kinetic_energy_j: NDArray
    mode_names: tuple[str, ...]
    area_names: tuple[str, ...]
    source: str

    def __len__(self) -> int:
        return int(self.hours.size)

    def take(self, index, source: str | None = None) -> Scenarios:
        """The scenarios at ``index`` (integers or a mask), in that order; ``source`` says
        where they came from (default this table's)."""
        return Scenarios(
            hours=self.hours[index],
            frequency_hz=self.frequency_hz[index],
            damping_ratio=self.damping_ratio[index],
            kinetic_energy_j=self.kinetic_energy_j[index],
            mode_names=self.mode_names,
            area_names=self.area_names,
            source=self.source if source is None else source,
        )

    @classmethod
    def of_case(cls, case: Case, hours, source: str = "the case") -> Scenarios:
        """The case's own operating point, repeated for each of ``hours``."""
        for k, m in enumerate(case.modes):
            for field in ("frequency_hz", "damping_ratio"):
                if isinstance(getattr(m, field), list):
                    raise CaseError.single(
                        case.source,
                        f"modes[{k}].{field}",
                        "an interval (an uncertain mode) is no operating point of a scenario "
                        "table, which gives the modes hour by hour: give a number in the case",
                        getattr(m, field),
                    )
        hours = np.asarray(hours, float)
        s = hours.size
        f = np.array([m.frequency_hz for m in case.modes], float)
        z = np.array([m.damping_ratio for m in case.modes], float)
        e = np.array([a.kinetic_energy_gws for a in case.areas.values()], float) * GWS_TO_J
        return cls(
            hours=hours,
            frequency_hz=np.tile(f, (s, 1)),
            damping_ratio=np.tile(z, (s, 1)),
            kinetic_energy_j=np.tile(e, (s, 1)),
            mode_names=tuple(m.name for m in case.modes),
            area_names=tuple(case.areas),
            source=source,
        )

    def to_frame(self) -> pd.DataFrame:
        """The table in the file layout (``hour``, ``<mode>.<field>``, ``<area>.<field>``)."""
        cols: dict[str, NDArray] = {"hour": self.hours}
        for k, m in enumerate(self.mode_names):
            cols[f"{m}.frequency_hz"] = self.frequency_hz[:, k]
            cols[f"{m}.damping_ratio"] = self.damping_ratio[:, k]
        for a, name in enumerate(self.area_names):
            cols[f"{name}.kinetic_energy_gws"] = self.kinetic_energy_j[:, a] / GWS_TO_J
        return pd.DataFrame(cols)

    def check_case(self, case: Case) -> None:
        """Raise ValueError unless the scenarios were made for ``case``'s modes and areas."""
        if self.mode_names != tuple(m.name for m in case.modes) or self.area_names != tuple(
            case.areas
        ):
            msg = "the scenarios belong to another case (modes or areas differ)"
            raise ValueError(msg)

    def case_at(self, case: Case, s: int) -> Case:
        """``case`` at scenario ``s``: its modes' frequencies and damping ratios and its areas'
        kinetic energies replaced by the scenario's, everything else as it is.

        The screening core and the optimiser on this case are the sweep's serial reference.
        """
        self.check_case(case)
        modes = [
            m.model_copy(
                update={
                    "frequency_hz": float(self.frequency_hz[s, k]),
                    "damping_ratio": float(self.damping_ratio[s, k]),
                }
            )
            for k, m in enumerate(case.modes)
        ]
        areas = {
            name: a.model_copy(
                update={"kinetic_energy_gws": float(self.kinetic_energy_j[s, i]) / GWS_TO_J}
            )
            for i, (name, a) in enumerate(case.areas.items())
        }
        return case.model_copy(update={"modes": modes, "areas": areas})

    def equivalent_energy_j(self, case: Case) -> NDArray:
        """:math:`E_\\mathrm{eq}` of each mode in each scenario, shape (S, K) [J]."""
        masks = group_masks(self.area_names, [m.between for m in case.modes])
        return participations_from_groups(self.kinetic_energy_j, masks)[1]


def read_scenarios(path: str | Path, case: Case) -> Scenarios:
    """Read a scenario table (CSV, or Parquet by its ``.parquet`` suffix) for ``case``.

    Raises
    ------
    CaseError
        Naming the file, the column and the value (with its row's line in a CSV): no such file,
        unreadable, no ``hour`` column, a column for no mode or area of the case, a repeated
        hour or column, an empty, non-numeric or non-finite cell, a frequency or energy not
        above 0, a damping ratio outside (0, 1).
    """
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise CaseError.single(src, "", "no such file")
    parquet = path.suffix.lower() in (".parquet", ".pq")
    try:
        if parquet:
            df = pd.read_parquet(path)
        else:
            df = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except ImportError:
        raise CaseError.single(
            src, "", "reading Parquet needs pyarrow: pip install 'advisor[sweep]'"
        ) from None
    except Exception as err:  # pandas raises many kinds on a malformed file
        raise CaseError.single(src, "", f"cannot read the table: {err}") from None
    columns = [str(c).strip() for c in df.columns]
    if not parquet:  # pandas renames a repeated header ("hour.1"): read the header itself
        with path.open(newline="", encoding="utf-8") as f:
            columns = [c.strip() for c in next(csv.reader(f), columns)]
    if len(set(columns)) != len(columns):
        dup = next(c for c in columns if columns.count(c) > 1)
        raise CaseError.single(src, dup, "the column is given twice")
    df.columns = columns
    if "hour" not in columns:
        raise CaseError.single(src, "hour", "the table needs an hour column")
    if len(df) == 0:
        raise CaseError.single(src, "", "the table has no rows")
    modes = {m.name: k for k, m in enumerate(case.modes)}
    areas = {a: i for i, a in enumerate(case.areas)}
    problems: list[Problem] = []
    targets: list[tuple[str, str, int, str]] = []  # column, kind, index, field
    for col in columns:
        if col == "hour":
            continue
        name, _, field = col.rpartition(".")
        if field in MODE_FIELDS and name in modes:
            targets.append((col, "mode", modes[name], field))
        elif field in AREA_FIELDS and name in areas:
            targets.append((col, "area", areas[name], field))
        else:
            problems.append(
                Problem(
                    col,
                    "not a column of a scenario table: give <mode>.frequency_hz, "
                    "<mode>.damping_ratio or <area>.kinetic_energy_gws for the case's modes "
                    f"({', '.join(modes)}) and areas ({', '.join(areas)})",
                )
            )
    if problems:
        raise CaseError(src, problems)
    values = {col: _numbers(df[col], src, col, parquet) for col in columns}
    hours = values["hour"]
    _, first = np.unique(hours, return_index=True)
    if first.size != hours.size:
        rep = np.setdiff1d(np.arange(hours.size), first)[0]
        raise CaseError.single(src, "hour", f"repeated ({_where(rep, parquet)})", hours[rep])
    out = Scenarios.of_case(case, hours, source=src)
    for col, kind, idx, field in targets:
        v = values[col]
        if field == "damping_ratio":
            bad = ~((v > 0) & (v < 1))
            rule = "must lie in (0, 1)"
        else:
            bad = ~(v > 0)
            rule = "must be above 0"
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise CaseError.single(src, col, f"{rule} ({_where(r, parquet)})", v[r])
        if kind == "mode":
            getattr(out, field)[:, idx] = v
        else:
            out.kinetic_energy_j[:, idx] = v * GWS_TO_J
    return out


def _where(row: int, parquet: bool) -> str:
    return f"row {row + 1} of the data" if parquet else f"line {row + 2}"


def _numbers(col: pd.Series, src: str, name: str, parquet: bool) -> NDArray:
    """A column as finite floats, or the first bad cell named."""
    values = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        r = int(np.flatnonzero(bad)[0])
        cell = col.iloc[r]
        what = "empty" if str(cell).strip() == "" else "not a finite number"
        raise CaseError.single(src, name, f"{what} ({_where(r, parquet)})", cell)
    return values


def inertia_decline(case: Case, steps: int, share_per_step: float, start: float = 0.0) -> Scenarios:
    r"""Scenarios of declining synchronous inertia: step s keeps :math:`1 - s r` of it.

    Every area's kinetic energy is :math:`E_a (1 - s r)` at step s = 0 .. steps-1; a mode's
    frequency rises as :math:`f_k \sqrt{E_{\mathrm{eq},k} / E_{\mathrm{eq},k}(s)}` (the swing
    equation's :math:`\omega^2 = K_s / M` at fixed synchronising power), its damping ratio is
    the case's. Labels ``start + s``.

    Raises
    ------
    CaseError
        When ``steps`` < 1, ``share_per_step`` is outside [0, 1), or the last step leaves no
        inertia.
    """
    if steps < 1:
        raise CaseError.single("inertia_decline", "steps", "must be at least 1", steps)
    if not (0.0 <= share_per_step < 1.0):
        raise CaseError.single(
            "inertia_decline", "share_per_step", "must lie in [0, 1)", share_per_step
        )
    keep = 1.0 - share_per_step * np.arange(steps)
    if keep[-1] <= 0.0:
        raise CaseError.single(
            "inertia_decline",
            "steps",
            f"the last step leaves no inertia ({share_per_step:g} per step)",
            steps,
        )
    source = f"inertia_decline(steps={steps}, share_per_step={share_per_step:g})"
    out = Scenarios.of_case(case, start + np.arange(steps), source=source)
    out.kinetic_energy_j[:] *= keep[:, None]
    out.frequency_hz[:] /= np.sqrt(keep)[:, None]  # E_eq scales with keep too
    return out


def monte_carlo(
    case: Case,
    draws: int,
    seed: int,
    damping_sigma: float = 0.0,
    frequency_sigma: float = 0.0,
    energy_sigma: float = 0.0,
) -> Scenarios:
    r"""Lognormal draws about the case's values: :math:`x = x_0 e^{\sigma z}`, z standard normal.

    Each mode's damping and frequency and each area's energy are drawn independently (the
    case's value is the median). A damping ratio drawn at 1 or above is redrawn. Labels
    0 .. draws-1; the same seed gives the same table.

    Raises
    ------
    CaseError
        When ``draws`` < 1 or a sigma is negative or not finite.
    """
    if draws < 1:
        raise CaseError.single("monte_carlo", "draws", "must be at least 1", draws)
    for name, sigma in (
        ("damping_sigma", damping_sigma),
        ("frequency_sigma", frequency_sigma),
        ("energy_sigma", energy_sigma),
    ):
        if not (math.isfinite(sigma) and sigma >= 0):
            raise CaseError.single("monte_carlo", name, "must be a finite value >= 0", sigma)
    rng = np.random.default_rng(seed)
    source = (
        f"monte_carlo(draws={draws}, seed={seed}, damping_sigma={damping_sigma:g}, "
        f"frequency_sigma={frequency_sigma:g}, energy_sigma={energy_sigma:g})"
    )
    out = Scenarios.of_case(case, np.arange(draws), source=source)
    k = len(case.modes)
    z = out.damping_ratio * np.exp(damping_sigma * rng.standard_normal((draws, k)))
    for _ in range(100):  # redraw the (rare) ratios at or above 1
        high = z >= 1.0
        if not high.any():
            break
        z[high] = out.damping_ratio[high] * np.exp(damping_sigma * rng.standard_normal(high.sum()))
    else:
        raise CaseError.single(
            "monte_carlo", "damping_sigma", "draws keep reaching 1", damping_sigma
        )
    out.damping_ratio[:] = z
    out.frequency_hz[:] *= np.exp(frequency_sigma * rng.standard_normal((draws, k)))
    out.kinetic_energy_j[:] *= np.exp(
        energy_sigma * rng.standard_normal(out.kinetic_energy_j.shape)
    )
    return out
