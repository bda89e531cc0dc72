r"""The planning margin: how far below the limit the verdict and the plan stay, per row.

A planner cannot sign a plan that sits exactly on the limit when the modal data it rests on is
uncertain. The case may ask for a margin (issue 18):

- ``planning_margin_share`` :math:`s` (of the limit, :math:`0 \le s < 1`) or
  ``planning_margin_mhz`` :math:`m` at the top level, for every mode;
- the same two fields on a mode, for that mode in place of the case's;
- ``advisor screen|optimize|sweep --margin-share S``: :math:`s` for every mode, in place of every
  margin the case gives (:func:`with_margin_share`).

A ``validation:`` block (written by ``advisor validate --write-case``) gives, per output, the
model's worst error :math:`e` as a share of the simulated response. A deviation the model puts
at :math:`\Delta f` may then be :math:`(1 + e)\,\Delta f` in truth, within the limit
:math:`\Delta f_\max` when :math:`\Delta f \le \Delta f_\max / (1 + e)`, a margin of
:math:`e / (1 + e)` of the limit; the advisor asks :math:`e` itself, which is more. A margin asked
below it is raised to it, with a note.

Each row (mode k, observed area or network output o) is then checked against its *planning
limit* :math:`\Delta f_\max - m_{ko}`. This module computes the margins; it knows no physics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .case import Case

__all__ = [
    "Margins",
    "largest_site_swing_mw",
    "row_margins",
    "validated_error_share",
    "with_margin_share",
]


@dataclass(frozen=True)
class Margins:
    """The margin kept on every row of a study.

    Attributes
    ----------
    limit_hz : float
        The case's limit :math:`\\Delta f_\\max` [Hz].
    kept_hz : numpy.ndarray
        Margin kept below it per mode and observed output, shape (K, O) [Hz].
    notes : tuple of str
        What was raised to the validated error, in words.
    """

    limit_hz: float
    kept_hz: NDArray
    notes: tuple[str, ...] = ()

    @property
    def planning_limit_hz(self) -> NDArray:
        """The limit less the margin per row, shape (K, O) [Hz]."""
        return self.limit_hz - self.kept_hz

    @property
    def any(self) -> bool:
        """Whether any row keeps a margin."""
        return bool(np.any(self.kept_hz > 0))


def _asked_hz(spec, limit_hz: float) -> float | None:
    """The margin a case or mode asks for [Hz], None when it gives none."""
    if spec.planning_margin_mhz is not None:
        return spec.planning_margin_mhz / 1e3
    if spec.planning_margin_share is not None:
        return spec.planning_margin_share * limit_hz
    return None


def row_margins(case: Case, mode_names, output_names) -> Margins:
    """The margin of every row of a study of ``case``.

    Parameters
    ----------
    case : Case
        Its margins and ``validation`` block.
    mode_names : sequence of str
        The study's modes (K): the case's modes, or ``network`` on a network grid, where only
        the case's top-level margin and the validation apply.
    output_names : sequence of str
        The study's observed areas or network outputs (O).

    Returns
    -------
    Margins
        Per row, the margin asked (the mode's, else the case's, else 0), raised to the
        validation's error at that output where that is more.
    """
    limit = case.max_deviation_mhz / 1e3  # mHz to Hz, correctly rounded (36 * 1e-3 is 1 ulp above)
    top = _asked_hz(case, limit) or 0.0
    per_mode = {m.name: _asked_hz(m, limit) for m in case.modes}
    asked = np.array([top if per_mode.get(k) is None else per_mode[k] for k in mode_names])
    kept = np.repeat(asked[:, None], len(output_names), axis=1).astype(float)
    notes: list[str] = []
    if case.validation is None:
        return Margins(limit, kept)
    outputs = {o: i for i, o in enumerate(output_names)}
    modes = {k: i for i, k in enumerate(mode_names)}
    unmatched = []
    swing_mw = largest_site_swing_mw(case)
    groups: dict[tuple[str, str | None], list] = {}
    for v in case.validation.outputs:  # the entries of one output (and mode), every amplitude
        groups.setdefault((v.output, v.mode), []).append(v)
    for (output, mode), entries in groups.items():
        o = outputs.get(output)
        ks = list(range(len(mode_names))) if mode is None else [modes.get(mode)]
        if o is None or ks == [None]:
            unmatched.append(output if mode is None else f"{mode}/{output}")
            continue
        share, why = validated_error_share(entries, swing_mw)
        floor = share * limit
        for k in ks:
            if kept[k, o] < floor:
                notes.append(
                    f"planning margin on {mode_names[k]} at {output} raised from "
                    f"{kept[k, o] * 1e3:.3f} to {floor * 1e3:.3f} mHz: the validated model "
                    f"error there is {100 * share:.2f} % ({why})"
                )
                kept[k, o] = floor
    if unmatched:
        notes.append(
            "validation outputs not screened here, their error not applied: " + ", ".join(unmatched)
        )
    return Margins(limit, kept, tuple(notes))


def largest_site_swing_mw(case: Case) -> float:
    """The largest swing of any site: its jobs' grid-side swings N (P_TDP - P_idle) / eta
    added, each job at its requested size at every site it may run at [MW]."""
    from .forcing import swing_power_w

    per_site: dict[str, float] = {}
    for job in case.jobs:
        gpu = case.gpu(job.gpu_model)
        for name in job.candidate_sites:
            eff = case.sites[name].efficiency
            w = float(swing_power_w(job.gpus, gpu.tdp_w, gpu.idle_w, eff))
            per_site[name] = per_site.get(name, 0.0) + w
    return max(per_site.values(), default=0.0) / 1e6


def validated_error_share(entries, swing_mw: float) -> tuple[float, str]:
    r"""The model error to plan for at one output, from its validation entries [-], and why.

    One amplitude: its error (the worst of its entries), whatever the swing. Two or more
    (issue 18, item 5): the linear model loses accuracy as the swing grows (measured on the
    IEEE 39-bus at bus 12, T = 2 s, the outputs' errors 0.5-1.9 % at 100 MW, 1.0-4.1 % at
    200 MW, 1.3-6.6 % at 300 MW), so the error is taken at the largest site swing :math:`A` of
    the case (:func:`largest_site_swing_mw`), with :math:`e_i` the worst error validated at
    amplitude :math:`A_i`:

    - :math:`A \le A_1`: :math:`e_1`;
    - :math:`A_i < A \le A_{i+1}`: :math:`\max_{l \le i+1} e_l`, the error of the next amplitude
      validated above (safe for an error that grows with the swing; the chord between the two
      would not be: at bus 3 it gives 0.95 % at 200 MW, where ANDES shows 0.97 %);
    - beyond the largest: that error grown along the line through the two largest amplitudes,
      :math:`e_n + \max(0, (e_n - e_{n-1})/(A_n - A_{n-1}))\,(A - A_n)`, extrapolated (said in
      ``why``: validate at that swing to know it).

    Each site's share of a deviation is at most the deviation itself, so
    :math:`e(A_\max)\,\Delta f_\max` bounds :math:`\sum_s e(A_s)\,\Delta f_s` at the limit: the
    per-site margin growing with the site's swing, held as a margin on the limit that does not
    depend on the plan.
    """
    by_amp: dict[float, float] = {}
    for v in entries:
        by_amp[v.amplitude_mw] = max(by_amp.get(v.amplitude_mw, 0.0), v.error_share)
    amps = sorted(by_amp)
    errors = np.maximum.accumulate([by_amp[a] for a in amps])  # the worst up to each amplitude
    if len(amps) == 1:
        return float(errors[0]), f"at {amps[0]:g} MW"
    rate = max(0.0, (errors[-1] - errors[-2]) / (amps[-1] - amps[-2]))  # per MW
    if swing_mw <= amps[-1]:
        i = int(np.searchsorted(amps, swing_mw))  # the first amplitude >= the swing
        share = float(errors[i])
        why = f"validated at {amps[i]:g} MW, at or above the largest site swing {swing_mw:g} MW"
    else:
        share = float(errors[-1] + rate * (swing_mw - amps[-1]))
        why = (
            f"extrapolated to the largest site swing {swing_mw:g} MW from {amps[-2]:g} and "
            f"{amps[-1]:g} MW, {100 * rate * 100:.2f} % per 100 MW; validate at that swing"
        )
    return min(share, MAX_ERROR_SHARE), why


#: The most error a margin is raised to, so that some of the limit is left [-].
MAX_ERROR_SHARE = 0.99


def study_margins(case: Case, study) -> Margins:
    """:func:`row_margins` over a study's modes and observed areas (or network outputs)."""
    grid = study.grid
    outputs = [grid.area_names[a] for a in study.observed]
    return row_margins(case, grid.mode_names, outputs)


def with_margin_share(case: Case, share: float | None) -> Case:
    """The case with ``share`` as the margin of every mode (``--margin-share``).

    The case's own margins, top-level and per mode, are replaced; its validation still raises
    the margin where its error is more. ``None`` returns the case unchanged.

    Raises
    ------
    CaseError
        If ``share`` is not in [0, 1), naming ``--margin-share``.
    """
    if share is None:
        return case
    from .errors import CaseError

    if not (0.0 <= share < 1.0):
        raise CaseError.single("--margin-share", "", "must be a share in [0, 1)", share)
    modes = [
        m.model_copy(update={"planning_margin_share": None, "planning_margin_mhz": None})
        for m in case.modes
    ]
    out = case.model_copy(
        update={"planning_margin_share": share, "planning_margin_mhz": None, "modes": modes}
    )
    out._source = case.source
    return out
