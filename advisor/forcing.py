r"""BSP forcing: the square-wave power of a synchronous training job and its spectral lines.

A job of :math:`N` GPUs in lockstep draws, at the grid side, the two-level square wave of the
paper's eq. (1) (``eq:squarewave``)

.. math::

    P(t) = P_\mathrm{floor} + \Delta P\, s(t), \qquad
    \Delta P = \frac{N (P_\mathrm{TDP} - P_\mathrm{idle})}{\eta},

with :math:`s(t) \in \{0, 1\}` of duty :math:`d` and period :math:`T`. Its Fourier series holds a
line at every harmonic :math:`n f_c = n / T` of per-GPU amplitude

.. math::

    a_n(d) = \frac{2}{\pi} \frac{(P_\mathrm{TDP} - P_\mathrm{idle}) |\sin(n \pi d)|}{n \eta}.

Everything here is per GPU and in SI units (W, s, Hz) unless a name says otherwise.

References
----------
.. [1] C. Chaudhary et al., "A Pre-Dispatch Resonance Safety Criterion for AI Training
   Clusters", Sec. II, eqs. (1)-(3) and Table I (``../shared/paper``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "GPU_CATALOGUE",
    "SIN_VANISHED",
    "GpuModel",
    "floor_power_w",
    "harmonic_amplitude_w",
    "harmonic_frequency_hz",
    "harmonic_orders",
    "mean_power_w",
    "peak_power_w",
    "sin_n_pi_d",
    "swing_per_gpu_w",
    "swing_power_w",
]

#: A harmonic whose :math:`|\sin(n\pi d)|` is below this is absent: the duty makes it vanish
#: (e.g. the even harmonics at d = 0.5, the fifth at d = 0.8) and what is left is the round-off
#: of a decimal duty, never a line to constrain.
SIN_VANISHED = 1e-12


@dataclass(frozen=True)
class GpuModel:
    """Board power of one accelerator model.

    Parameters
    ----------
    tdp_w : float
        Power in the compute phase, the thermal design power [W].
    idle_w : float
        Power in the communication (AllReduce) phase [W].
    source : str
        Where the figures come from.
    """

    tdp_w: float
    idle_w: float
    source: str = ""


#: Built-in accelerator models. A case's ``gpu_models`` adds to these (and may override one).
GPU_CATALOGUE: dict[str, GpuModel] = {
    "H100": GpuModel(700.0, 100.0, "paper Table I (NVIDIA H100 SXM5 TDP; measured idle)"),
    "H200": GpuModel(700.0, 100.0, "NVIDIA H200 SXM TDP 700 W; idle taken as the H100's"),
    "A100": GpuModel(400.0, 60.0, "NVIDIA A100 SXM4 TDP 400 W; representative idle"),
    "B200": GpuModel(1000.0, 140.0, "NVIDIA B200 TDP 1000 W; representative idle"),
}


def swing_per_gpu_w(tdp_w: ArrayLike, idle_w: ArrayLike, efficiency: ArrayLike) -> NDArray:
    r"""Grid-side power swing of one GPU between phases, eq. (2) per GPU [W].

    Parameters
    ----------
    tdp_w, idle_w : array_like
        Compute-phase and communication-phase board power [W].
    efficiency : array_like
        Power-chain efficiency from grid intake to GPU board, in (0, 1] [-]. Losses inflate the
        swing seen by the grid, so the board swing is divided by it.

    Returns
    -------
    numpy.ndarray
        :math:`(P_\mathrm{TDP} - P_\mathrm{idle}) / \eta` [W].

    Examples
    --------
    >>> round(float(swing_per_gpu_w(700.0, 100.0, 0.9)), 1)
    666.7
    """
    tdp_w, idle_w, efficiency = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (tdp_w, idle_w, efficiency))
    )
    if np.any(idle_w > tdp_w):
        msg = "idle_w must not exceed tdp_w"
        raise ValueError(msg)
    if np.any((efficiency <= 0) | (efficiency > 1)):
        msg = "efficiency must be in (0, 1]"
        raise ValueError(msg)
    return (tdp_w - idle_w) / efficiency


def swing_power_w(n_gpu: ArrayLike, tdp_w: ArrayLike, idle_w: ArrayLike, efficiency: ArrayLike):
    r"""Grid-side swing of a cluster, :math:`\Delta P` of eq. (2) [W]."""
    return np.asarray(n_gpu, dtype=float) * swing_per_gpu_w(tdp_w, idle_w, efficiency)


def floor_power_w(n_gpu: ArrayLike, idle_w: ArrayLike, efficiency: ArrayLike) -> NDArray:
    r"""Grid-side idle-phase floor :math:`P_\mathrm{floor} = N P_\mathrm{idle} / \eta` [W]."""
    return np.asarray(n_gpu, dtype=float) * np.asarray(idle_w, float) / np.asarray(efficiency)


def peak_power_w(n_gpu: ArrayLike, tdp_w: ArrayLike, efficiency: ArrayLike) -> NDArray:
    r"""Grid-side compute-phase peak :math:`N P_\mathrm{TDP} / \eta` [W]."""
    return np.asarray(n_gpu, dtype=float) * np.asarray(tdp_w, float) / np.asarray(efficiency)


def mean_power_w(
    n_gpu: ArrayLike, duty: ArrayLike, tdp_w: ArrayLike, idle_w: ArrayLike, efficiency: ArrayLike
) -> NDArray:
    r"""Grid-side mean draw of a cluster over a period [W]: the floor plus the duty's share of
    the swing, :math:`N (d P_\mathrm{TDP} + (1 - d) P_\mathrm{idle}) / \eta`.

    Examples
    --------
    >>> round(float(mean_power_w(150_000, 0.8, 700.0, 100.0, 0.9)) / 1e6, 3)
    96.667
    """
    floor = floor_power_w(n_gpu, idle_w, efficiency)
    return floor + np.asarray(duty, float) * swing_power_w(n_gpu, tdp_w, idle_w, efficiency)


def harmonic_orders(harmonics: int) -> NDArray:
    """The harmonic orders counted, ``1 .. harmonics`` as an int array."""
    if harmonics < 1:
        msg = f"harmonics must be at least 1, got {harmonics}"
        raise ValueError(msg)
    return np.arange(1, int(harmonics) + 1)


def sin_n_pi_d(n: ArrayLike, duty: ArrayLike) -> NDArray:
    r""":math:`|\sin(n \pi d)|`, exactly zero where the duty makes harmonic ``n`` vanish.

    The argument is reduced to :math:`n d - \mathrm{round}(n d)` before the sine, so that
    :math:`n d` near an integer gives a tiny remainder rather than the round-off of
    ``sin`` at a large argument; a result below :data:`SIN_VANISHED` is set to 0.

    Parameters
    ----------
    n : array_like of int
        Harmonic order(s).
    duty : array_like
        Compute duty :math:`d = t_\mathrm{comp}/T` in (0, 1) [-].

    Returns
    -------
    numpy.ndarray
        :math:`|\sin(n\pi d)|` broadcast over ``n`` and ``duty``.

    Examples
    --------
    >>> sin_n_pi_d([1, 2, 5], 0.8).round(4).tolist()
    [0.5878, 0.9511, 0.0]
    """
    x = np.asarray(n, dtype=float) * np.asarray(duty, dtype=float)
    s = np.abs(np.sin(np.pi * (x - np.round(x))))
    return np.where(s < SIN_VANISHED, 0.0, s)


def harmonic_amplitude_w(n: ArrayLike, duty: ArrayLike, swing_w: ArrayLike) -> NDArray:
    r"""Fourier amplitude of harmonic ``n`` of the square wave [W].

    Parameters
    ----------
    n : array_like of int
        Harmonic order(s), 1 for the fundamental.
    duty : array_like
        Compute duty in (0, 1) [-].
    swing_w : array_like
        Square-wave swing, per GPU or for the cluster, grid side [W]
        (see :func:`swing_per_gpu_w`).

    Returns
    -------
    numpy.ndarray
        :math:`(2/\pi)\,\Delta P\,|\sin(n\pi d)|/n` [W]; exactly 0 for a vanished harmonic.

    Notes
    -----
    With the swing per GPU this is the paper's :math:`a_n(d)` (Sec. III-D); ``n = 1`` gives
    eq. (3) (``eq:fundamental``) and the per-GPU fundamental :math:`a = 249` W of Table I for an
    H100 at :math:`d = 0.8`, :math:`\eta = 0.9`.

    Examples
    --------
    >>> round(float(harmonic_amplitude_w(1, 0.8, swing_per_gpu_w(700, 100, 0.9))), 1)
    249.5
    """
    n = np.asarray(n, dtype=float)
    return (2.0 / np.pi) * np.asarray(swing_w, dtype=float) * sin_n_pi_d(n, duty) / n


def harmonic_frequency_hz(n: ArrayLike, iteration_period_s: ArrayLike) -> NDArray:
    """Frequency of harmonic ``n`` of a job with period ``iteration_period_s``: n / T [Hz]."""
    return np.asarray(n, dtype=float) / np.asarray(iteration_period_s, dtype=float)
