r"""The paper's equations written out again, sharing no code with the package (issue 14, item 1).

Everything here is typed from ``/work/shared/paper/resonance-criterion.tex`` and imports only
numpy and scipy, never ``advisor``: the tests compare the package against these.

- the square-wave line (Sec. III-D): :math:`a_n(d) = (2/(n\pi))\,\Delta P\,|\sin(n\pi d)|`,
  with the grid-side swing per GPU :math:`\Delta P = (P_\mathrm{TDP} - P_\mathrm{idle})/\eta`
  (eq. 2);
- the modal gain, eq. (5):
  :math:`|\Delta f_o| / P = |b_a b_o| f_s f / (4\pi E_\mathrm{eq}
  \sqrt{(f_k^2 - f^2)^2 + (2\zeta_k f_k f)^2})`, with :math:`B = E_2/(E_1+E_2)` and
  :math:`E_\mathrm{eq} = E_1E_2/(E_1+E_2)` (Sec. III-A);
- :math:`N^*`, eq. (8), and :math:`N^*_\min`, eq. (9), with the harmonic extension
  :math:`N^*_n = [n\sin(\pi d)/|\sin(n\pi d)|]\,N^*(n f_c)`;
- the two-area swing equations in the time domain, :func:`two_area_response`.

Participations of the second group (Sec. III-A, centre-of-inertia decomposition). The two
machine groups obey :math:`(2E_i/\omega_s)\,\dot\omega_i = P_i - P_{\mathrm{tie},i}` with
:math:`P_{\mathrm{tie},1} = -P_{\mathrm{tie},2}`; subtracting, the relative angle
:math:`\delta = \delta_1 - \delta_2` obeys

.. math::

    \ddot\delta + 2\zeta_k\omega_k\dot\delta + \omega_k^2\delta
    = \frac{\omega_s}{2}\left(\frac{P_1(t)}{E_1} - \frac{P_2(t)}{E_2}\right),

which is eq. (4) for :math:`P_2 = 0` (:math:`\omega_s B/(2E_\mathrm{eq}) = \omega_s/(2E_1)`).
The centre of inertia moves at :math:`(E_1\omega_1 + E_2\omega_2)/(E_1+E_2)`, so area 1 deviates
from it by :math:`+E_2/(E_1+E_2)\,\dot\delta` and area 2 by :math:`-E_1/(E_1+E_2)\,\dot\delta`:
an injection in area 2 drives the mode in antiphase with one in area 1.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

#: Sec. IV, Table I and II: the IEEE 39-bus two-area data and the H100.
FS_HZ = 60.0
E1_J = 28.27e9  # generators 2-10 (area 1, "new_england" / "area1")
E2_J = 50.0e9  # generator 1 (area 2, "new_york" / "area2")
B = E2_J / (E1_J + E2_J)  # 0.639
E_EQ_J = E1_J * E2_J / (E1_J + E2_J)  # 18.06 GW s
FK_HZ = 0.6
TDP_W, IDLE_W, ETA = 700.0, 100.0, 0.9
SWING_W = (TDP_W - IDLE_W) / ETA  # eq. (2) per GPU: 666.7 W


def line_amplitude_w(n, duty, swing_w=SWING_W):
    r"""Square-wave line :math:`a_n(d) = (2/(n\pi))\,\Delta P\,|\sin(n\pi d)|` [W]."""
    n = np.asarray(n, float)
    return 2.0 / (n * math.pi) * swing_w * np.abs(np.sin(n * math.pi * duty))


def modal_gain_hz_per_w(f_hz, fk_hz, zeta, e_eq_j=E_EQ_J, b_inj=B, b_obs=B, fs_hz=FS_HZ):
    """Eq. (5) per watt of line amplitude [Hz/W]."""
    f = np.asarray(f_hz, float)
    radical = np.sqrt((fk_hz**2 - f**2) ** 2 + (2.0 * zeta * fk_hz * f) ** 2)
    return abs(b_inj * b_obs) * fs_hz * f / (4.0 * math.pi * e_eq_j * radical)


def per_gpu_lines_hz(period_s, duty, harmonics, fk_hz, zeta, e_eq_j=E_EQ_J, b_inj=B, b_obs=B):
    """Per-GPU deviation of lines n = 1..harmonics, a_n(d) times eq. (5) at n/T [Hz]."""
    n = np.arange(1, harmonics + 1)
    return line_amplitude_w(n, duty) * modal_gain_hz_per_w(
        n / period_s, fk_hz, zeta, e_eq_j, b_inj, b_obs
    )


def n_star_eq8(period_s, fk_hz, zeta, limit_hz, a_w, e_eq_j=E_EQ_J, b=B, fs_hz=FS_HZ):
    """Eq. (8) [GPUs]."""
    fc = 1.0 / period_s
    radical = math.sqrt((fk_hz**2 - fc**2) ** 2 + (2.0 * zeta * fk_hz * fc) ** 2)
    return 4.0 * math.pi * e_eq_j * limit_hz * radical / (b**2 * fs_hz * fc * a_w)


def n_star_min_eq9(fk_hz, zeta, limit_hz, a_w, e_eq_j=E_EQ_J, b=B, fs_hz=FS_HZ):
    """Eq. (9) [GPUs]."""
    return 8.0 * math.pi * e_eq_j * limit_hz * zeta * fk_hz / (b**2 * fs_hz * a_w)


def steady_peak_fourier_hz(
    period_s, duty, n_gpu, fk_hz, zeta, lines=2000, samples=4000, area=1, e1_j=E1_J, e2_j=E2_J
):
    r"""Peak of the periodic steady :math:`|\Delta f_1|` of one job in area ``area`` [Hz].

    Derivation. The square wave of duty d starting a compute phase at t = 0 is
    :math:`s(t) = d + \mathrm{Re}\sum_{n\ge1} s_n e^{j n \Omega t}` with
    :math:`s_n = (2/T)\int_0^{dT} e^{-jn\Omega t}dt = (1 - e^{-j2\pi n d})/(j\pi n)`,
    :math:`\Omega = 2\pi/T` (:math:`|s_n| = (2/(n\pi))|\sin(n\pi d)|`, the paper's line). The
    relative speed :math:`v = \dot\delta` answers a forcing :math:`K P e^{j\omega t}` of the
    oscillator above with :math:`j\omega K / (\omega_k^2 - \omega^2 + 2j\zeta_k\omega_k\omega)`
    (zero at DC), :math:`K = \pm\omega_s/(2E_i)`; area 1 sees :math:`E_2/(E_1+E_2)\,v/(2\pi)`.
    The series of v falls as 1/n^2; ``lines`` terms and ``samples`` instants per period give the
    peak to about 1e-5 relative.
    """
    e = e1_j + e2_j
    k = (2 * math.pi * FS_HZ / (2 * e1_j)) if area == 1 else -(2 * math.pi * FS_HZ / (2 * e2_j))
    wk = 2 * math.pi * fk_hz
    n = np.arange(1, lines + 1)
    w = n * 2 * math.pi / period_s
    s_n = (1 - np.exp(-2j * math.pi * n * duty)) / (1j * math.pi * n)
    h = 1j * w * k / (wk**2 - w**2 + 2j * zeta * wk * w)
    t = np.linspace(0.0, period_s, samples, endpoint=False)
    power = n_gpu * SWING_W
    v = np.zeros(samples)
    for chunk in range(0, lines, 500):
        sl = slice(chunk, chunk + 500)
        v += np.real((s_n[sl] * h[sl])[None, :] * np.exp(1j * np.outer(t, w[sl]))).sum(axis=1)
    return float(np.abs(e2_j / e * power * v).max() / (2 * math.pi))


def _job_edges(period_s, duty, start_s, phase_s, end_s):
    """Instants where one job's level can change in [start, end] [s]."""
    cycle0 = start_s - phase_s % period_s
    k = np.arange(-1, math.ceil((end_s - cycle0) / period_s) + 1)
    edges = np.concatenate([cycle0 + k * period_s, cycle0 + (k + duty) * period_s, [start_s]])
    return edges[(edges >= start_s) & (edges <= end_s)]


def _job_level(t, period_s, duty, start_s, phase_s):
    """1 in a compute phase, 0 idle or before the start."""
    if t < start_s:
        return 0.0
    return 1.0 if ((t - start_s + phase_s) % period_s) < duty * period_s else 0.0


def two_area_response(jobs, duration_s, fk_hz, zeta, limit_hz=None, e1_j=E1_J, e2_j=E2_J):
    r"""Time-domain :math:`\Delta f_1, \Delta f_2` of the two-area model by scipy's solve_ivp.

    Parameters
    ----------
    jobs : list of dict
        Each with ``area`` (1 or 2), ``power_w`` (the cluster's grid-side swing N ΔP [W]),
        ``period_s``, ``duty``, and optionally ``start_s`` and ``phase_s`` (how far into its cycle
        the job is at its start; 0 a compute phase starts) [s]. Before its start a job draws its
        floor, which is part of the operating point (no forcing).
    duration_s : float
        Simulated time from rest [s].
    fk_hz, zeta : float
        The mode.
    limit_hz : float, optional
        Threshold whose first crossing by :math:`|\Delta f_1|` is returned.

    Returns
    -------
    dict
        ``peak_hz`` and ``steady_peak_hz`` (last quarter) of :math:`|\Delta f_o|` per area
        (tuples for area 1 and 2), and ``crossing_s`` (``nan`` if never, or if no limit).

    Notes
    -----
    The forcing is constant between switching instants; each segment is integrated with
    ``rtol=1e-10`` and the speed's extrema inside it are located where the acceleration
    changes sign (brentq on the dense output), so peaks do not depend on a sampling step.
    """
    wk = 2 * math.pi * fk_hz
    ws = 2 * math.pi * FS_HZ
    e = e1_j + e2_j
    obs = (e2_j / e, -e1_j / e)  # area 1 and area 2 against the centre of inertia
    edges = [np.array([0.0, duration_s])]
    for job in jobs:
        edges.append(
            _job_edges(
                job["period_s"],
                job["duty"],
                job.get("start_s", 0.0),
                job.get("phase_s", 0.0),
                duration_s,
            )
        )
    edges = np.unique(np.concatenate(edges))
    steady_from = 0.75 * duration_s
    if 0 < steady_from < duration_s:
        edges = np.unique(np.append(edges, steady_from))

    def forcing(t):
        p = [0.0, 0.0]
        for job in jobs:
            lvl = _job_level(
                t, job["period_s"], job["duty"], job.get("start_s", 0.0), job.get("phase_s", 0.0)
            )
            p[job["area"] - 1] += lvl * job["power_w"]
        return ws / 2 * (p[0] / e1_j - p[1] / e2_j)

    x = np.zeros(2)
    peak = 0.0
    steady = 0.0
    crossing = math.nan
    for a, b in itertools.pairwise(edges):
        u = forcing(0.5 * (a + b))
        sol = solve_ivp(
            lambda t, y, u=u: [y[1], u - 2 * zeta * wk * y[1] - wk * wk * y[0]],
            (a, b),
            x,
            method="DOP853",
            rtol=1e-10,
            atol=1e-16,
            dense_output=True,
        )

        def accel(t, sol=sol, u=u):
            y = sol.sol(t)
            return u - 2 * zeta * wk * y[1] - wk * wk * y[0]

        tt = np.linspace(a, b, 64)
        acc = accel(tt)
        cand = [a, b]
        for i in np.flatnonzero(np.sign(acc[:-1]) * np.sign(acc[1:]) < 0):
            cand.append(brentq(accel, tt[i], tt[i + 1], xtol=1e-13))
        v = np.abs(sol.sol(np.array(cand))[1])
        seg_peak = float(v.max())
        if (
            limit_hz is not None
            and math.isnan(crossing)
            and seg_peak * obs[0] / (2 * math.pi) > (limit_hz)
        ):
            dense = np.linspace(a, b, 2001)
            over = np.abs(sol.sol(dense)[1]) * obs[0] / (2 * math.pi) - limit_hz
            i = int(np.flatnonzero(over > 0)[0])
            if i == 0:
                crossing = float(a)
            else:
                crossing = brentq(
                    lambda t, sol=sol: abs(sol.sol(t)[1]) * obs[0] / (2 * math.pi) - limit_hz,
                    dense[i - 1],
                    dense[i],
                    xtol=1e-12,
                )
        peak = max(peak, seg_peak)
        if a >= steady_from:
            steady = max(steady, seg_peak)
        x = sol.y[:, -1]
    scale = [abs(b) / (2 * math.pi) for b in obs]
    return {
        "peak_hz": tuple(peak * s for s in scale),
        "steady_peak_hz": tuple(steady * s for s in scale),
        "crossing_s": crossing,
    }
