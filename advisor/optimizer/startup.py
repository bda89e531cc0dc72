r"""``optimize --startup``: rows that bound the start-up from rest, per GPU, per option.

A job switched on at :math:`t_0` from rest draws :math:`H(t - t_0)\,s(t)`, its square wave
:math:`s(t) = d P + \sum_n a_n \cos(\omega_n t + \phi_n)` (mean :math:`dP`, lines
:math:`a_n` at :math:`\omega_n = 2\pi n/T`) cut at its start. Each mode's oscillator (paper eq. 4,
:math:`\ddot\delta + 2\sigma\dot\delta + \omega_k^2\delta = g\,\Delta P`,
:math:`\sigma = \zeta\omega_k`, :math:`\omega_d = \omega_k\sqrt{1-\zeta^2}`) is linear, so the
speed :math:`\dot\delta` is the sum of the responses, from rest, to the mean's step and to each
line switched on:

* **The mean's step.** :math:`\dot\delta = (g\,dP/\omega_d)\,e^{-\sigma t}\sin\omega_d t`, whose
  largest value (where :math:`\tan\omega_d t = \omega_d/\sigma`) is exactly
  :math:`g\,dP\,e^{-\zeta\varphi/\sqrt{1-\zeta^2}}/\omega_k`, with
  :math:`\varphi = \arctan(\sqrt{1-\zeta^2}/\zeta)`.
* **A line switched on.** Its response is the steady one, of speed amplitude
  :math:`V = \omega Y`, :math:`Y = g a/|\omega_k^2 - \omega^2 + 2i\zeta\omega_k\omega|`, plus the
  free oscillation that cancels the steady state at the start: with the steady state there at
  :math:`(y, v) = (Y\cos\psi, -\omega Y\sin\psi)`, the free speed is
  :math:`e^{-\sigma\tau}(v_0\cos\omega_d\tau - \frac{\omega_k^2 y_0 + \sigma v_0}{\omega_d}
  \sin\omega_d\tau)` from :math:`(y_0, v_0) = -(y, v)`, at most
  :math:`\|(v_0, (\omega_k^2 y_0 + \sigma v_0)/\omega_d)\| = Y\,\|M(\cos\psi, \sin\psi)\|
  \le Y\,s_\max(M)`, :math:`M = \begin{pmatrix} 0 & -\omega \\ \omega_k^2/\omega_d &
  -\sigma\omega/\omega_d \end{pmatrix}` (Cauchy-Schwarz, then the largest singular value over
  every phase :math:`\psi`). So the line's start-up speed is at most
  :math:`V (1 + s_\max(M)/\omega)`: its steady deviation times a factor, about 2 on resonance
  and towards 1 far above it.

By the triangle inequality the start-up of a fleet is at most the sum of these over every job,
line and the means, whatever the jobs' phases and start times: a bound linear in the sizes, so
a per-GPU coefficient per option and row (mode, observed area), added to the programme as one
row each beside the deviation rows. The lines are the case's ``harmonics``, as in the screen;
a job with power smoothing counts its full swing as its mean (an upper bound of the mean of its
smoothed wave above its floor). The bound holds for every job started at full swing; it does not
use a soft start.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from collections.abc import Iterator

import numpy as np
from numpy.typing import NDArray

from ..coefficients import Study, line_coefficients_hz
from ..grid import ModalGrid
from ..smoothing import fleet_amplitudes_w

__all__ = [
    "constraining",
    "line_transient_factor",
    "mean_step_hz",
    "startup_coefficients_hz",
    "startup_rows",
    "step_peak_s",
]

_ON: contextvars.ContextVar[bool] = contextvars.ContextVar("startup_rows", default=False)


@contextlib.contextmanager
def constraining(on: bool = True) -> Iterator[None]:
    """Within this block, every programme :func:`advisor.optimizer.plan._build` builds carries
    the start-up rows (``optimize(..., startup=True)``)."""
    token = _ON.set(bool(on))
    try:
        yield
    finally:
        _ON.reset(token)


def step_peak_s(fk_hz: NDArray, zeta: NDArray) -> NDArray:
    r"""The largest speed after a unit step of the forcing from rest,
    :math:`\max_t e^{-\sigma t}\sin(\omega_d t)/\omega_d
    = e^{-\zeta\varphi/\sqrt{1-\zeta^2}}/\omega_k` [s] (module doc)."""
    wk = 2.0 * math.pi * np.asarray(fk_hz, float)
    z = np.asarray(zeta, float)
    root = np.sqrt(1.0 - z * z)
    return np.exp(-z * np.arctan2(root, z) / root) / wk


def line_transient_factor(f_hz: NDArray, fk_hz: NDArray, zeta: NDArray) -> NDArray:
    r"""The factor :math:`1 + s_\max(M)/\omega` bounding a line's start-up peak over its
    steady amplitude, for a line at ``f_hz`` on a mode at ``fk_hz`` and ``zeta`` (module doc)
    [-]; the arguments broadcast."""
    w = 2.0 * math.pi * np.asarray(f_hz, float)
    wk = 2.0 * math.pi * np.asarray(fk_hz, float)
    z = np.asarray(zeta, float)
    wd = wk * np.sqrt(1.0 - z * z)
    sigma = z * wk
    # M = [[0, -w], [wk^2/wd, -sigma w/wd]]: s_max^2 = (F + sqrt(F^2 - 4 det^2)) / 2
    frob = w * w + (wk * wk / wd) ** 2 + (sigma * w / wd) ** 2
    det = w * wk * wk / wd
    s_max = np.sqrt(0.5 * (frob + np.sqrt(np.maximum(frob * frob - 4.0 * det * det, 0.0))))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w > 0, 1.0 + s_max / w, 1.0)


def startup_coefficients_hz(study: Study, job: NDArray, period_s: NDArray, duty: NDArray):
    """Per-GPU bound of the start-up peak from rest of each (job, period, duty) column, shape
    (K, O, X) [Hz per GPU] (module doc): the lines' steady deviations
    (:func:`~advisor.coefficients.line_coefficients_hz`) each times
    :func:`line_transient_factor`, summed, plus the mean's step."""
    grid = study.grid
    if not isinstance(grid, ModalGrid):
        msg = "the start-up rows need the two-area modes (plan a network case with --two-area)"
        raise ValueError(msg)
    fl = study.fleet
    job = np.asarray(job, dtype=int)
    k = len(grid.mode_names)
    period = np.asarray(period_s, float)[None, None, :]
    d = np.asarray(duty, float)[None, None, :]
    modes = np.arange(k)[:, None, None]
    f_hz, c = line_coefficients_hz(
        grid,
        study.harmonics,
        modes,
        fl.area_index[job][None, None, :],
        study.observed[None, :, None],
        period,
        d,
        fl.swing_w[job][None, None, :],
        amplitude_w=fleet_amplitudes_w(fl, study.harmonics, period, d, jobs=job[None, None, :]),
    )
    factor = line_transient_factor(
        f_hz, grid.frequency_hz[modes][..., None], grid.damping_ratio[modes][..., None]
    )
    lines = np.sum(c * factor, axis=-1)  # (K, O, X)
    return lines + mean_step_hz(study, job, duty)


def mean_step_hz(study: Study, job, duty) -> NDArray:
    r"""The peak of the response to each column's mean switched on, per GPU, shape (K, O, X)
    [Hz per GPU]: :math:`f_s |b_a b_o|\,d\,P\,m_k / (2E_\mathrm{eq})` with :math:`m_k` from
    :func:`step_peak_s` (:math:`\Delta f = |b_o| \omega_s b_a dP m_k / (2 E_\mathrm{eq} 2\pi)`);
    a job with power smoothing counts its full swing ``P``. ``job`` and ``duty`` broadcast
    to (X,)."""
    grid, fl = study.grid, study.fleet
    job, duty = np.broadcast_arrays(np.asarray(job, dtype=int), np.asarray(duty, float))
    job, duty = job.ravel(), duty.ravel()
    profiles = tuple(getattr(fl, "smoothing", ()) or ())
    smoothed = np.array([j < len(profiles) and profiles[j] is not None for j in job], bool)
    mean_w = np.where(smoothed, 1.0, duty) * fl.swing_w[job]  # (X,)
    weight = np.abs(
        grid.participation[:, fl.area_index[job]][:, None, :]
        * grid.participation[:, study.observed][:, :, None]
    )  # (K, O, X)
    per_w = (
        grid.nominal_frequency_hz
        * step_peak_s(grid.frequency_hz, grid.damping_ratio)
        / (2.0 * grid.equivalent_energy_j)
    )
    return weight * per_w[:, None, None] * mean_w[None, None, :]


def startup_rows(study: Study, job: NDArray, period_s: NDArray, duty: NDArray) -> NDArray:
    """The programme's start-up rows, shape (K·O, X) [Hz per GPU] (mode, then observed area),
    under :func:`constraining`; an empty (0, X) array otherwise."""
    job = np.asarray(job, dtype=int)
    if not _ON.get():
        return np.zeros((0, job.size))
    c = startup_coefficients_hz(study, job, period_s, duty)
    return c.reshape(-1, job.size)
