r"""Verify from telemetry: does a job run as it declared, and is it safe on its measured lines?

``advisor.verify(trace, case, job)`` and ``advisor verify TRACE --case CASE --job NAME`` are the
same thing. The trace is read and checked by :mod:`advisor.telemetry`; its lines are scaled to the
job at the grid side, compared with the declared schedule, and put through the modal gains in
place of the ideal square wave.

Scaling to the grid side
    An ``nvidia-smi`` trace is the board power of the GPUs it lists (``gpus_in_trace`` of a plain
    CSV says the same of a plain trace): it is scaled by ``job.gpus / gpus_in_trace`` and divided
    by the site's efficiency. Any other trace is taken as the job's grid-side power as metered.

Checks (each with its tolerance, all reported)
    ``period``: :math:`|T - T_d| \le` ``period_tolerance`` :math:`T_d`, with :math:`T_d`
    declared. ``duty``: :math:`|d - d_d| \le` ``duty_tolerance`` (for a job with
    ``power_smoothing``, :math:`d_d` of its smoothed wave,
    :func:`advisor.smoothing.job_power_duty`).
    ``power level``: the mean between the declared idle floor and peak, N P/η at the grid
    (a unit slip or a wrong ``gpus_in_trace`` shows here).
    ``lines``: every measured line no larger than :math:`(2/\pi)\Delta P (1+\epsilon) +
    2\sigma_n`, :math:`\epsilon` = ``amplitude_tolerance``: the largest line that any power
    within the declared envelope [idle, TDP] can hold, whatever its shape (a forward/backward
    split, unequal ramps, a dip) and however the meter samples it. A larger line means more
    power swings than the case declared.
    ``swing``: the two levels of the fitted wave no further apart than
    :math:`(1+\epsilon)\,N (P_\mathrm{TDP}-P_\mathrm{idle})/\eta`.
    ``power smoothing`` (a job declaring ``power_smoothing``): the fitted levels against the
    profile's steady wave, no wider swing and no lower level
    (:func:`advisor.smoothing.trace_check`).

A meter that averages (nvidia-smi's ``power.draw`` is a 1 s average on Ampere and newer GPUs)
multiplies line n by :math:`\mathrm{sinc}(n f_0 \tau)`: the lines are divided by it where its
gain is at least :data:`MIN_METER_GAIN`, and the lines it hides are taken at the declared model.

Safety on the measured lines
    Per mode and observed area, the job alone under the case's rule with the measured lines
    (frequency :math:`n f_0`, amplitude :math:`A_n`), and an upper figure with every amplitude at
    :math:`A_n + 2\sigma_n` and every line at the worst frequency within
    :math:`n (f_0 \pm 2\sigma_f)`; the standard errors allow for residuals correlated in
    time. Beside it, the trace itself drives each mode's oscillator exactly
    (``deviation_trace_mhz``, after five modal time constants of each stretch between gaps):
    phase wander and restarts spread the lines, and a fixed-phase fit then understates what
    the mode, which remembers only a few periods, sees. A row is ``safe`` when the larger of
    the two upper figures is within the limit, ``unsafe`` when the estimate or the trace's
    figure is over it, ``inconclusive`` between. The fleet rows put the measured lines in place
    of the job's ideal ones beside the rest of the case as declared, on the rows the job
    reaches.

Data that cannot carry a verdict (too short, too coarse for the harmonics counted, gaps over
``max_gap_share`` of the record, unsorted, duplicate or missing values) raise
:class:`~advisor.errors.CaseError` naming the file: no verdict is better than a wrong one.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from .case import Case, load_case
from .coefficients import Study
from .criterion import fleet_deviation_hz, rule_deviation_per_gpu_hz
from .errors import CaseError
from .forcing import swing_power_w
from .grid import frequency_gain_hz_per_w
from .jsonable import jsonable
from .meters import ReadOptions, read_traces
from .modal_trace import envelope_bound_s, level_crossings, trace_mode_peaks
from .smoothing import job_lines_w, job_power_duty, job_trace_check
from .telemetry import LineEstimate, Trace, estimate_lines

__all__ = ["VerifyResult", "verify"]

#: Default tolerances of the checks.
PERIOD_TOLERANCE = 0.01
DUTY_TOLERANCE = 0.05
AMPLITUDE_TOLERANCE = 0.02
MAX_GAP_SHARE = 0.25
#: Standard errors added for the upper figures.
SIGMAS = 2.0
#: A meter's averaging may hide a line: below this gain it is not undone but taken at the model.
MIN_METER_GAIN = 0.3
#: Above this share of the variance off the lines a verdict needs the trace's own figure.
JITTER_FOR_TRACE = 0.02
#: Refusals of :func:`~advisor.telemetry.estimate_lines` that mean a power without a period.
APERIODIC_REASONS = ("no periodic component", "the power is constant")

LINE_COLUMNS = [
    "harmonic",
    "frequency_hz",
    "amplitude_w",
    "amplitude_std_w",
    "declared_w",
    "bound_w",
    "seen",
]
MODE_COLUMNS = [
    "mode",
    "area",
    "deviation_mhz",
    "deviation_upper_mhz",
    "deviation_trace_mhz",
    "deviation_lines_mhz",
    "deviation_bound_mhz",
    "declared_deviation_mhz",
    "margin_mhz",
    "verdict",
]
FLEET_COLUMNS = ["mode", "area", "deviation_mhz", "deviation_upper_mhz", "margin_mhz", "verdict"]


@dataclass(frozen=True)
class VerifyResult:
    """What the trace shows.

    Attributes
    ----------
    case : Case
        The case holding the declared schedule.
    job : str
        The job verified.
    trace : Trace
        The trace as read (board or grid side, before scaling).
    estimate : LineEstimate
        The trace's lines, in the trace's own watts.
    scale : float
        Trace watts to the job's grid-side watts [-].
    lines : pandas.DataFrame
        Per harmonic (:data:`LINE_COLUMNS`), grid side [W]: measured amplitude and standard
        error, the declared ideal line ``declared_w`` and the bound at the measured duty.
    checks : pandas.DataFrame
        ``check, declared, measured, tolerance, passed, detail``.
    modes : pandas.DataFrame
        The job alone on its measured lines, per mode and observed area (:data:`MODE_COLUMNS`).
    fleet : pandas.DataFrame
        The fleet with the job's measured lines (:data:`FLEET_COLUMNS`).
    gaps_s : list of [float, float]
        Gaps in the record, from and to [s], never filled.
    notes : list of str
        What a reader should know about the data.
    """

    case: Case
    job: str
    trace: Trace
    estimate: LineEstimate
    scale: float
    lines: pd.DataFrame
    checks: pd.DataFrame
    modes: pd.DataFrame
    fleet: pd.DataFrame
    gaps_s: list[list[float]]
    notes: list[str] = field(default_factory=list)
    gpus_in_trace: int | None = None

    @property
    def conforms(self) -> bool:
        """True when every check against the declared schedule passes."""
        return bool(self.checks["passed"].all())

    @property
    def safe(self) -> bool:
        """True when every mode and fleet row is ``safe`` on the measured lines."""
        return bool(
            (self.modes["verdict"] == "safe").all() and (self.fleet["verdict"] == "safe").all()
        )

    @property
    def verdict(self) -> str:
        """``conforms`` or ``does not conform``, then ``safe``, ``unsafe`` or ``inconclusive``."""
        rows = pd.concat([self.modes["verdict"], self.fleet["verdict"]])
        safety = (
            "unsafe"
            if (rows == "unsafe").any()
            else "inconclusive"
            if (rows == "inconclusive").any()
            else "safe"
        )
        return f"{'conforms' if self.conforms else 'does not conform'}, {safety}"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (non-finite numbers as None)."""
        e = self.estimate
        tr = self.trace
        return jsonable(
            {
                "case": self.case.name,
                "source": self.case.source,
                "job": self.job,
                "trace": tr.source,
                "verdict": self.verdict,
                "conforms": self.conforms,
                "safe": self.safe,
                "rule": self.case.rule,
                "max_deviation_mhz": self.case.max_deviation_mhz,
                "data": {
                    "samples": int(tr.time_s.size),
                    "duration_s": float(tr.time_s[-1] - tr.time_s[0]),
                    "sample_interval_s": tr.sample_interval_s,
                    "gpus_in_trace": self.gpus_in_trace,
                    "meter_averaging_s": tr.averaging_s,
                    "scale_to_grid": self.scale,
                    "gaps_s": self.gaps_s,
                },
                "estimate": {
                    "iteration_period_s": e.crossing_period_s
                    if math.isfinite(e.crossing_period_s)
                    else e.period_s,
                    "iteration_period_std_s": e.crossing_period_std_s
                    if math.isfinite(e.crossing_period_s)
                    else e.frequency_std_hz / e.frequency_hz**2,
                    "period_spread": e.period_spread,
                    "frequency_hz": e.frequency_hz,
                    "frequency_std_hz": e.frequency_std_hz,
                    "duty": e.duty,
                    "swing_w": e.swing_w * self.scale,
                    "jitter": e.jitter,
                    "mean_w": e.mean_w * self.scale,
                },
                "lines": self.lines.to_dict(orient="records"),
                "checks": self.checks.to_dict(orient="records"),
                "modes": self.modes.to_dict(orient="records"),
                "fleet": self.fleet.to_dict(orient="records"),
                "notes": self.notes,
            }
        )

    def to_json(self, indent: int | None = 2) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)


def _row_verdict(estimate_hz: np.ndarray, upper_hz: np.ndarray, limit_hz: float) -> np.ndarray:
    return np.where(
        upper_hz <= limit_hz, "safe", np.where(estimate_hz > limit_hz, "unsafe", "inconclusive")
    )


def verify(
    trace: str | Path | Trace,
    case: str | Path | Case,
    job: str,
    *,
    gpus_in_trace: int | None = None,
    period_tolerance: float = PERIOD_TOLERANCE,
    duty_tolerance: float = DUTY_TOLERANCE,
    amplitude_tolerance: float = AMPLITUDE_TOLERANCE,
    max_gap_share: float = MAX_GAP_SHARE,
    meter_averaging_s: float | None = None,
    reading: ReadOptions | None = None,
) -> VerifyResult:
    """Check a job's power trace against its declared schedule and the grid's modes.

    Parameters
    ----------
    trace : str, pathlib.Path, a sequence of them, or Trace
        A trace file in any format :mod:`advisor.meters` reads (plain, nvidia-smi or DCGM), the
        files of the job's nodes (summed on a common time base, :func:`advisor.meters.align`),
        or a trace.
    case : str, pathlib.Path or Case
        The case declaring the job (its requested schedule is what is checked).
    job : str
        The job's name in the case.
    gpus_in_trace : int, optional
        GPUs whose *board* power the trace sums; default the nvidia-smi trace's own count, and a
        plain trace is grid-side power of the whole job.
    period_tolerance, duty_tolerance, amplitude_tolerance : float
        Relative period, absolute duty and relative amplitude tolerances of the checks [-].
    max_gap_share : float
        Largest share of the record that gaps may take before no verdict is given [-].
    meter_averaging_s : float, optional
        Window of the meter's moving average [s]; default the trace's own (1 s for nvidia-smi
        ``power.draw`` and ``power.draw.average``, 0 for ``power.draw.instant`` and plain
        traces). Lines are corrected by it; lines it hides are taken at the declared model.
    reading : advisor.meters.ReadOptions, optional
        What the files cannot say (time and power columns, unit, nvidia-smi field list, dcgmi
        dmon interval).

    Returns
    -------
    VerifyResult

    Raises
    ------
    CaseError
        For a bad case or trace, an unknown job, or data that cannot carry a verdict.
    """
    case = load_case(case)
    names = [j.name for j in case.jobs]
    if job not in names:
        raise CaseError.single(
            case.source, "jobs", f"no job of that name (jobs: {', '.join(names)})", job
        )
    j = names.index(job)
    spec = case.jobs[j]
    tr = trace if isinstance(trace, Trace) else read_traces(trace, reading)
    notes: list[str] = list(tr.notes)

    span = float(tr.time_s[-1] - tr.time_s[0])
    # the time without samples: a gap from a to b misses b - a less one sample interval
    gap_s = sum(b - a - tr.sample_interval_s for a, b in tr.gaps)
    if span > 0 and gap_s > max_gap_share * span:
        raise CaseError.single(
            tr.source,
            "",
            f"gaps cover {100 * gap_s / span:.0f} % of the record (at most "
            f"{100 * max_gap_share:.0f} %): too little data for a verdict",
            len(tr.gaps),
        )
    if tr.gaps:
        notes.append(
            f"{len(tr.gaps)} gap(s), {gap_s:.1f} s without samples in all "
            f"({100 * gap_s / span:.1f} % of the record), not filled: the fit uses the samples "
            "there are; the trace's own figure joins gaps shorter than a quarter of the fastest "
            "mode's period with straight lines and cuts the record at longer ones"
        )

    gpu = case.gpu(spec.gpu_model)
    eta = case.sites[spec.site].efficiency
    if gpus_in_trace is not None and tr.gpus is not None and gpus_in_trace != tr.gpus:
        raise CaseError.single(
            tr.source,
            "gpus_in_trace",
            f"the nvidia-smi trace lists {tr.gpus} GPU(s); {gpus_in_trace} contradicts it",
            gpus_in_trace,
        )
    board = gpus_in_trace if gpus_in_trace is not None else tr.gpus
    if board is not None:
        if board < 1:
            raise CaseError.single(tr.source, "gpus_in_trace", "must be at least 1", board)
        if board > spec.gpus:
            raise CaseError.single(
                tr.source,
                "gpus_in_trace",
                f"the trace holds more GPUs than job {job!r} runs ({spec.gpus:,})",
                board,
            )
        scale = spec.gpus / board / eta
    else:
        scale = 1.0

    study = Study.from_case(case)
    t_scan = study.scan_periods_s
    t_lo = min(t_scan[0], spec.requested_period_s) / 2.0
    t_hi = max(t_scan[1], spec.requested_period_s) * 2.0
    f_modes = study.grid.frequency_range_hz[1][  # an uncertain mode's highest frequency
        study.grid.participation[:, int(study.fleet.area_index[j])] != 0
    ]
    nyquist = 0.5 / tr.sample_interval_s
    if f_modes.size and float(f_modes.max()) >= nyquist:
        raise CaseError.single(
            tr.source,
            "",
            f"sample rate {2 * nyquist:.6g} Hz cannot resolve the {float(f_modes.max()):.3f} Hz "
            "mode the job reaches: a line driving it would show as an alias",
            round(2 * nyquist, 6),
        )
    try:
        est = estimate_lines(
            tr,
            case.harmonics,
            f_range_hz=(1.0 / t_hi, 1.0 / t_lo),
            resolve_hz=1.0 / spec.requested_period_s,
        )
    except CaseError as err:
        # a power without a periodic component (a smoothing profile that bridges the
        # communication phase, a job idle or stalled): nothing to fit, but what the trace does
        # to each mode can still be taken from it, and the declared schedule said whether to
        # expect a swing
        reason = str(err.problems[0].message) if err.problems else str(err)
        if not any(w in reason for w in APERIODIC_REASONS):
            raise
        est = _aperiodic_estimate(tr, spec.requested_period_s, case.harmonics)
        notes.append(
            f"the trace holds no periodic component ({reason}): its period, duty and lines "
            "cannot be measured; the modes' figures are the trace itself through each mode, "
            f"at the declared period {spec.requested_period_s:.4f} s for its warm-up"
        )
    averaging = tr.averaging_s if meter_averaging_s is None else float(meter_averaging_s)
    aperiodic = math.isinf(est.frequency_std_hz)
    spread = 0.0
    if not aperiodic:
        est, spread = _refine_by_crossings(tr, est, averaging, notes)
    if est.jitter > 0.2 and not aperiodic:
        notes.append(
            f"{100 * est.jitter:.0f} % of the trace's variance lies off the lines: the job is "
            "not strictly periodic; the deviation through each mode is also taken from the "
            "trace itself (deviation_trace_mhz)"
        )

    n = study.harmonics.astype(float)
    amp = est.amplitude_w * scale
    amp_std = est.amplitude_std_w * scale
    swing_declared = float(swing_power_w(spec.gpus, gpu.tdp_w, gpu.idle_w, eta))
    declared = job_lines_w(spec, gpu, eta, n, swing_declared)  # smoothed, if it declares so
    # any power within the declared envelope [idle, TDP] has lines no larger than (2/π) ΔP
    bound = np.full(n.size, 2.0 / math.pi * swing_declared)
    seen = np.isfinite(amp)
    if (~seen).any():
        notes.append(
            f"harmonic(s) {', '.join(str(int(k)) for k in n[~seen])} lie at or above the "
            f"meter's Nyquist frequency ({0.5 / tr.sample_interval_s:g} Hz): not measured; "
            "their lines are taken at the declared model in the line figures and at the bound "
            "of any power within the declared envelope in the trace's figure"
        )
        amp = np.where(seen, amp, declared)
        amp_std = np.where(seen, amp_std, 0.0)
    if averaging > 0:
        # a moving average of τ multiplies line n by sinc(n f0 τ); undo it where it can be
        # undone, and take the lines it hides at the declared model
        gain = np.abs(np.sinc(n * est.frequency_hz * averaging))
        seen = seen & (gain >= MIN_METER_GAIN)
        amp = np.where(seen, amp / np.maximum(gain, MIN_METER_GAIN), 0.0)
        amp_std = np.where(seen, amp_std / np.maximum(gain, MIN_METER_GAIN), 0.0)
        hidden = declared
        amp = np.where(seen, amp, hidden)
        notes.append(
            f"the meter averages over {averaging:g} s (nvidia-smi power.draw on Ampere and "
            "newer GPUs): lines corrected by 1/sinc(n f0 τ); "
            + (
                f"harmonic(s) {', '.join(str(int(k)) for k in n[~seen])} it hides "
                f"(below {100 * MIN_METER_GAIN:.0f} % gain) are taken at the declared model; "
                if (~seen).any()
                else ""
            )
            + "query power.draw.instant for the lines themselves"
        )
    samples_per_period = est.period_s / tr.sample_interval_s
    for q in (1, 2):
        if abs(q * samples_per_period - round(q * samples_per_period)) < 0.01 * q:
            notes.append(
                f"the meter samples {samples_per_period:.3f} times a period, in step with the "
                f"wave every {q} period(s): the harmonics above its Nyquist frequency fold onto "
                "the lines counted"
            )
            break
    lines = pd.DataFrame(
        {
            "harmonic": n.astype(int),
            "frequency_hz": n * est.frequency_hz,
            "amplitude_w": amp,
            "amplitude_std_w": amp_std,
            "declared_w": declared,
            "bound_w": bound,
            "seen": seen,
        }
    )[LINE_COLUMNS]

    checks = _checks(
        spec, est, scale, amp, amp_std, bound, swing_declared, gpu, eta,
        period_tolerance, duty_tolerance, amplitude_tolerance, averaging, seen,
    )  # fmt: skip

    through = _through_modes(
        tr, scale, study, j, est.period_s, swing_declared, averaging, spread, declared
    )
    if np.isnan(through.central).any():
        notes.append(
            "on some mode the trace gives no figure of its own (no stretch of the record "
            "between gaps holds two periods, or the meter's averaging hides the mode's band); "
            "there the verdict rests on the lines"
        )
    if np.isnan(through.central).any() and est.jitter > JITTER_FOR_TRACE:
        notes.append(
            f"with {100 * est.jitter:.0f} % of the variance off the lines and no figure from the "
            "trace itself, a row the lines call safe is only inconclusive"
        )
    # the envelope bound holds for a power that keeps to the envelope: the level, the swing and
    # the lines checks run and passed (an averaging meter's swing is not checked: no cap there)
    kept = checks.set_index("check")
    level_ok = bool(kept.loc["power level", "passed"]) and bool(kept.loc["lines", "passed"])
    swing_ok = bool(kept.loc["swing", "checked"]) and bool(kept.loc["swing", "passed"])
    modes, fleet = _safety(study, j, est, amp, amp_std, through, swing_declared,
                           level_ok and swing_ok)  # fmt: skip
    return VerifyResult(
        case=case,
        job=job,
        trace=tr,
        estimate=est,
        scale=scale,
        lines=lines,
        checks=checks,
        modes=modes,
        fleet=fleet,
        gaps_s=[[a, b] for a, b in tr.gaps],
        notes=notes,
        gpus_in_trace=board,
    )


def _checks(
    spec, est: LineEstimate, scale, amp, amp_std, bound, swing_declared, gpu, eta,
    p_tol, d_tol, a_tol, averaging=0.0, seen=None,
) -> pd.DataFrame:  # fmt: skip
    """Each check: the declared value, the measured one, the interval it must lie in; an
    averaging meter smears the edges, so duty and swing are not checked on its trace. The lines
    check covers the lines the meter shows (``seen``); its detail names those it cannot."""
    t_decl, d_decl = spec.requested_period_s, job_power_duty(spec, gpu)
    t_std = est.frequency_std_hz / est.frequency_hz**2
    t_meas = est.period_s
    if math.isfinite(est.crossing_period_s):
        t_meas, t_std = est.crossing_period_s, est.crossing_period_std_s
    allowed = bound * (1 + a_tol) + 2.0 * amp_std
    seen = np.ones(amp.size, bool) if seen is None else np.asarray(seen, bool)
    worst = int(np.argmax(np.where(seen, amp / allowed, -np.inf)))
    unseen_note = (
        f"; harmonic(s) {', '.join(str(k + 1) for k in np.flatnonzero(~seen))} not measured "
        "(the meter cannot show them): not checked, bounded in the trace's figure"
        if (~seen).any()
        else ""
    )
    swing = est.swing_w * scale
    mean = est.mean_w * scale
    floor_w = spec.gpus * gpu.idle_w / eta
    peak_w = spec.gpus * gpu.tdp_w / eta
    rows = [
        {
            "check": "period",
            "declared": t_decl,
            "measured": t_meas,
            "lower": t_decl * (1 - p_tol),
            "upper": t_decl * (1 + p_tol),
            "detail": f"T_iter {t_meas:.4f} ± {t_std:.2g} s against {t_decl:.4f} s "
            f"(± {100 * p_tol:g} %)",
        },
        {
            "check": "duty",
            "declared": d_decl,
            "measured": est.duty,
            "lower": d_decl - d_tol,
            "upper": d_decl + d_tol,
            "detail": f"duty {est.duty:.3f} against {d_decl:.3f} (± {d_tol:g})",
        },
        {
            "check": "power level",
            "declared": spec.requested_duty * peak_w + (1 - spec.requested_duty) * floor_w,
            "measured": mean,
            "lower": floor_w * (1 - a_tol),
            "upper": peak_w * (1 + a_tol),
            "detail": f"mean {mean / 1e6:,.3f} MW against the declared idle floor "
            f"{floor_w / 1e6:,.3f} MW and peak {peak_w / 1e6:,.3f} MW at the grid (it must lie "
            "between them: a unit or --gpus-in-trace slip shows here)",
        },
        {
            "check": "lines",
            "declared": float(bound[worst]),
            "measured": float(amp[worst]),
            "lower": 0.0,
            "upper": float(allowed[worst]),
            "detail": f"largest line against the bound of any power within the declared "
            f"envelope, (2/π) ΔP = {bound[0] / 1e6:.3f} MW: harmonic {worst + 1} at "
            f"{amp[worst] / 1e6:.3f} MW (+{100 * a_tol:g} %, +2σ)" + unseen_note,
        },
        {
            "check": "swing",
            "declared": swing_declared,
            "measured": swing,
            "lower": 0.0,
            "upper": (1 + a_tol) * swing_declared,
            "detail": f"swing {swing / 1e6:.3f} MW against {swing_declared / 1e6:.3f} MW "
            f"declared (+{100 * a_tol:g} %)",
        },
    ]
    smoothing = job_trace_check(spec, gpu, eta, est.low_w * scale, est.high_w * scale, a_tol)
    rows += [smoothing] if smoothing else []
    if math.isinf(est.frequency_std_hz):
        # no periodic component: the period, duty and lines cannot be measured. The trace
        # conforms only if the declared schedule swings no more than the trace's own variation
        # (a profile that bridges the communication phase); otherwise the job is not running
        # as declared
        for row in rows:
            if row["check"] in ("period", "duty", "lines"):
                row.update(measured=math.nan, detail=row["check"] + " — not checked: the trace "
                           "holds no periodic component")  # fmt: skip
        expected = float(np.max(job_lines_w(spec, gpu, eta, np.arange(1, 2), swing_declared)))
        rows.append(
            {
                "check": "periodic component",
                "declared": expected,
                "measured": 0.0,
                "lower": 0.0,
                "upper": expected * (1 + a_tol) + 2.0 * 0.25 * max(0.0, est.swing_w * scale),
                "detail": f"the declared schedule's fundamental is {expected / 1e6:.3f} MW; the "
                "trace holds no periodic component",
            }
        )
        rows[-1]["passed_if"] = expected <= 0.02 * swing_declared
    df = pd.DataFrame(rows)
    df["checked"] = ~(df["check"].isin(["duty", "swing", "power smoothing"]) & (averaging > 0))
    df.loc[df["measured"].isna(), "checked"] = False
    inside = (df["measured"] >= df["lower"]) & (df["measured"] <= df["upper"])
    df["passed"] = inside | ~df["checked"]
    if "passed_if" in df:
        # the periodic component: passed when the schedule declares (next to) no swing
        rule = df["passed_if"].notna()
        df.loc[rule, "passed"] = df.loc[rule, "passed_if"].astype(bool)
    averaged = ~df["checked"] & df["measured"].notna()
    df.loc[averaged, "detail"] += " — not checked: the meter averages the power"
    return df[["check", "declared", "measured", "lower", "upper", "checked", "passed", "detail"]]


def _aperiodic_estimate(tr: Trace, period_s: float, harmonics: int) -> LineEstimate:
    """A placeholder estimate of a trace without a periodic component: no lines (NaN), the
    declared period (infinitely uncertain, which marks it), its levels the 2nd and 98th
    percentiles."""
    lo, hi = (float(v) for v in np.percentile(tr.power_w, [2.0, 98.0]))
    nan = np.full(int(harmonics), np.nan)
    return LineEstimate(
        1.0 / period_s, math.inf, nan, nan.copy(), math.nan, hi - lo, 1.0,
        float(tr.power_w.mean()), lo, hi,
    )  # fmt: skip


def _refine_by_crossings(
    tr: Trace, est: LineEstimate, averaging_s: float, notes: list[str]
) -> tuple[LineEstimate, float]:
    """Duty, levels and period from the trace's crossings of its midpoint, and the period's
    relative spread (jitter) [-].

    The fitted lines hold fixed phases over the whole record, so under a phase walk their
    waveform is the wave smeared over the walk: its duty and swing are biased (a duty of 0.8
    read as 0.74-0.76 at 2 % jitter). The crossings (:func:`advisor.modal_trace.level_crossings`)
    follow every period as it comes. They are used where they describe the trace: at least
    four rises, nine in ten intervals within a quarter of the fitted period and their mean
    within 5 % of it (a wave of two levels); otherwise the fit stands. An averaging meter smears
    the edges, so its duty and swing stay the fit's (and are not checked).
    """
    lo, hi, rising, _, duty = level_crossings(tr.time_s, tr.power_w)
    if rising.size < 5:
        return est, 0.0
    gaps = np.array(tr.gaps, float).reshape(-1, 2)
    start, end = rising[:-1], rising[1:]
    across = ((gaps[:, 0][None, :] >= start[:, None]) & (gaps[:, 0][None, :] < end[:, None])).any(
        axis=1
    )
    step = end - start
    t_fit = est.period_s
    good = (~across) & (np.abs(step / t_fit - 1.0) <= 0.25)
    if good.sum() < 4 or good.mean() < 0.9:
        return est, 0.0
    period = float(step[good].mean())
    if abs(period / t_fit - 1.0) > 0.05:
        return est, 0.0
    spread = float(step[good].std() / period)
    std_hz = spread / period / math.sqrt(good.sum()) if good.sum() > 1 else est.frequency_std_hz
    changes = {"crossing_period_s": period, "crossing_period_std_s": std_hz * period**2,
               "period_spread": spread}  # fmt: skip
    if averaging_s == 0 and math.isfinite(duty):
        changes.update(duty=duty, swing_w=hi - lo, low_w=lo, high_w=hi)
        notes.append(
            f"period, duty and levels from the trace's {rising.size} rises through its "
            f"midpoint (period spread {100 * spread:.1f} %), not from the fitted lines, whose "
            "fixed phases smear a wandering wave"
        )
    return dataclasses.replace(est, **changes), spread


@dataclass(frozen=True)
class _Through:
    """The trace through each mode at each observed area [Hz], shape (K, O) each."""

    central: NDArray
    upper: NDArray
    bound: NDArray


def _through_modes(
    tr: Trace, scale: float, study: Study, j: int, period_s: float, swing_w: float,
    averaging_s: float, spread: float, declared_w: NDArray,
) -> _Through:  # fmt: skip
    """What the trace itself does to each mode (:func:`advisor.modal_trace.trace_mode_peaks`),
    and the bound of any power within the declared envelope
    (:func:`advisor.modal_trace.envelope_bound_s`), per mode and observed area [Hz]; the
    envelope's width is the declared swing or the samples' whole range, the wider.

    The central and upper figures are NaN where the trace gives none: no stretch of two
    periods, or an averaging meter whose gain at the mode's frequency is below
    :data:`MIN_METER_GAIN`. A mode the job's area takes no part in is exactly 0. An uncertain
    mode has no closed-form worst for a trace (one signal of many lines): its figures and bound
    are the largest over samples of its box at its least damping
    (:meth:`advisor.grid.ModalGrid.sample_modes`: a grid in f_k² and each declared line's worst
    mode), and :func:`_safety` keeps the upper figure at least the measured lines' worst over the
    box.
    """
    grid = study.grid
    inj = int(study.fleet.area_index[j])
    b_inj = grid.participation[:, inj]
    weight = np.abs(b_inj[:, None] * grid.participation[:, study.observed])  # (K, O)
    per_w = grid.nominal_frequency_hz / (2.0 * grid.equivalent_energy_j)  # (K,) Hz/(W s)
    k = grid.frequency_hz.size
    central = np.zeros(k)
    upper = np.zeros(k)
    reach = b_inj != 0
    # an uncertain mode: the largest over samples of its box (ModalGrid.sample_modes)
    lines_hz = study.harmonics / period_s
    owner, fk_s, zeta_s = grid.sample_modes(np.flatnonzero(reach), lines_hz)
    if reach.any():
        peaks = trace_mode_peaks(
            tr.time_s, tr.power_w * scale, fk_s, zeta_s,
            period_s, swing_w, averaging_s=averaging_s, min_meter_gain=MIN_METER_GAIN,
            period_spread=spread, declared_lines_w=declared_w,
        )  # fmt: skip
        c, u = peaks.central, peaks.upper
        if averaging_s > 0:
            hidden = np.abs(np.sinc(fk_s * averaging_s)) < MIN_METER_GAIN
            c, u = np.where(hidden, np.nan, c), np.where(hidden, np.nan, u)
        central[reach] = _largest_of(owner, c, int(reach.sum()))
        upper[reach] = _largest_of(owner, u, int(reach.sum()))
    # the envelope: the declared swing, or the samples' whole range where that is wider (a spike
    # between the levels the checks measure still drives the mode)
    width_w = max(swing_w, float(np.ptp(tr.power_w)) * scale)
    bound = np.array(0.5 * width_w * envelope_bound_s(grid.frequency_hz, grid.damping_ratio))
    if reach.any():
        bound[reach] = _largest_of(
            owner, 0.5 * width_w * envelope_bound_s(fk_s, zeta_s), int(reach.sum())
        )
    to_hz = (per_w * 1.0)[:, None] * weight
    return _Through(central[:, None] * to_hz, upper[:, None] * to_hz, bound[:, None] * to_hz)


def _largest_of(owner: NDArray, values: NDArray, groups: int) -> NDArray:
    """The largest of ``values`` in each group of ``owner`` (0 .. groups - 1); NaN where any
    value of the group is NaN (a figure the trace does not give at one sample it does not
    give for the box)."""
    out = np.full(groups, -np.inf)
    with np.errstate(invalid="ignore"):
        np.maximum.at(out, owner, values)
    return out


def _safety(study: Study, j: int, est: LineEstimate, amp, amp_std, through: _Through,
            swing_declared: float, envelope_holds: bool):  # fmt: skip
    """Per mode and observed area, the job alone; and the fleet rows it reaches.

    The figure each row's verdict rests on (``deviation_upper_mhz``) is the trace's own upper
    figure (every watt it measured in the mode's band, and a bound of what it cannot show),
    where the trace gives one, and the lines' upper figure under the case's rule where it does
    not; never above the bound of any power within the declared envelope when the trace keeps
    to that envelope (its power level and swing checks pass), since that bound holds whatever
    the trace. The estimate (``deviation_mhz``) is the trace's central figure, or the lines'.
    ``deviation_lines_mhz`` is the case's rule on the measured lines, the screen's view of
    them; under ``line`` it counts only the largest line and under ``envelope`` every line at
    its worst phase, so it may fall below or above what the mode sees.
    """
    grid, lim = study.grid, study.limit_hz
    k, o, _, _ = study.shape
    n = study.harmonics.astype(float)
    obs = study.observed
    inj = int(study.fleet.area_index[j])
    weight = np.abs(grid.participation[:, inj][:, None] * grid.participation[:, obs])  # (K, O)

    def gain(f_hz):  # f_hz (K, 1, N) or (1, 1, N) -> unit-participation gain (K, 1, N)
        fk, zeta = grid.mode_at(f_hz, np.arange(k)[:, None, None])  # an uncertain mode's worst
        return frequency_gain_hz_per_w(
            f_hz,
            fk,
            zeta,
            grid.equivalent_energy_j[:, None, None],
            1.0,
            1.0,
            grid.nominal_frequency_hz,
        )

    f_lines = n * est.frequency_hz
    # the gain peaks at f = f_k (an uncertain mode's worst gain at f_lo,
    # ModalGrid.peak_frequency_hz), so its largest value over an interval is there, clipped to it
    half = SIGMAS * est.frequency_std_hz * n if math.isfinite(est.frequency_std_hz) else n * 0.0
    f_worst = np.clip(
        grid.peak_frequency_hz[:, None, None],
        (f_lines - half)[None, None],
        (f_lines + half)[None, None],
    )
    lines_est = gain(f_lines[None, None, :]) * weight[..., None] * amp  # (K, O, N)
    lines_up = gain(f_worst) * weight[..., None] * (amp + SIGMAS * amp_std)
    dev = rule_deviation_per_gpu_hz(lines_est, study.rule)
    dev_up = rule_deviation_per_gpu_hz(lines_up, study.rule)

    f_ideal, c_ideal = study.coefficients()  # (K, O, J, N)
    declared = rule_deviation_per_gpu_hz(c_ideal[:, :, j], study.rule) * study.fleet.n_gpu[j]

    has_trace = np.isfinite(through.central) & np.isfinite(through.upper)
    # without the trace's own figure, the upper figure is the most the measured lines can give
    # together (every line at its worst phase), whatever the case's rule
    dev_up_all = rule_deviation_per_gpu_hz(lines_up, "envelope")
    fig_est = np.where(has_trace, through.central, dev)
    fig_up = np.where(has_trace, through.upper, np.maximum(dev_up, dev_up_all))
    if envelope_holds:
        fig_up = np.minimum(fig_up, through.bound)
        fig_est = np.minimum(fig_est, fig_up)
    if grid.uncertain:
        # the trace's own figures and the envelope's bound are at the nominal (midpoint) mode;
        # the upper figure is never below the measured lines' worst over the box
        fig_up = np.maximum(fig_up, np.maximum(dev_up, dev_up_all))

    km, om = np.meshgrid(np.arange(k), np.arange(o), indexing="ij")
    mode_names = np.array(grid.mode_names, dtype=object)[km.ravel()]
    area_names = np.array(grid.area_names, dtype=object)[obs[om.ravel()]]
    verdict = _row_verdict(fig_est.ravel(), fig_up.ravel(), lim)
    proven = envelope_holds & (through.bound.ravel() <= lim)
    jittery = est.jitter > JITTER_FOR_TRACE
    verdict = np.where(
        (verdict == "safe") & ~has_trace.ravel() & jittery & ~proven, "inconclusive", verdict
    )
    modes = pd.DataFrame(
        {
            "mode": mode_names,
            "area": area_names,
            "deviation_mhz": fig_est.ravel() * 1e3,
            "deviation_upper_mhz": fig_up.ravel() * 1e3,
            "deviation_trace_mhz": through.central.ravel() * 1e3,
            "deviation_lines_mhz": dev.ravel() * 1e3,
            "deviation_bound_mhz": through.bound.ravel() * 1e3,
            "declared_deviation_mhz": declared.ravel() * 1e3,
            "margin_mhz": (lim - fig_up.ravel()) * 1e3,
            "verdict": verdict,
        }
    )[MODE_COLUMNS]

    # the fleet: the job's ideal lines replaced by its measured ones (as one "GPU")
    n_gpu = study.fleet.n_gpu.copy()
    n_gpu[j] = 1.0
    f_all = np.array(np.broadcast_to(f_ideal, c_ideal.shape))
    f_all[:, :, j] = f_lines
    coincide = grid.coincidence_hz(0.0)  # an uncertain mode's widest
    out = []
    for lines_j in (lines_est, lines_up):
        c_all = c_ideal.copy()
        c_all[:, :, j] = lines_j
        out.append(fleet_deviation_hz(f_all, c_all, n_gpu, study.rule, coincidence_hz=coincide))
    fl_est, fl_up = (x.reshape(k, o) for x in out)
    # where the trace gives its own figure: that figure beside the rest of the fleet, each other
    # job at the sum of its lines (the most its steady response can reach at any phases) in
    # the upper figure, under the case's rule in the estimate. Unsynchronised jobs beat up to
    # the sum of their peaks, so the sum is the fleet's figure (the triangle inequality).
    others = np.delete(c_ideal, j, axis=2)
    others_n = np.delete(study.fleet.n_gpu, j)
    others_env = (others.sum(axis=-1) * others_n).sum(axis=-1)
    others_rule = (rule_deviation_per_gpu_hz(others, study.rule) * others_n).sum(axis=-1)
    fl_up = np.where(has_trace, fig_up + others_env, fl_up)
    fl_est = np.where(has_trace, fig_est + others_rule, fl_est)
    fl_verdict = _row_verdict(fl_est.ravel(), fl_up.ravel(), lim)
    fl_verdict = np.where(
        (fl_verdict == "safe") & ~has_trace.ravel() & jittery, "inconclusive", fl_verdict
    )
    # the job's rows: only those it reaches (its site and the area both in the mode)
    reach = (weight > 0).ravel()
    fleet = pd.DataFrame(
        {
            "mode": mode_names,
            "area": area_names,
            "deviation_mhz": fl_est.ravel() * 1e3,
            "deviation_upper_mhz": fl_up.ravel() * 1e3,
            "margin_mhz": (lim - fl_up.ravel()) * 1e3,
            "verdict": fl_verdict,
        }
    )[FLEET_COLUMNS]
    return modes, fleet[reach].reset_index(drop=True)
