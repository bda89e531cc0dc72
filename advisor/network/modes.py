r"""Electromechanical modes of a linearised network: frequency, damping, shapes, coherent groups.

The modes are the finite eigenvalues of the pencil :math:`(J, \mathrm{diag}\,T)` of
:mod:`advisor.network.model` (the algebraic variables and zero-time-constant states kept: the
honest model, nothing reduced away that may be singular), with left and right eigenvectors.
:func:`eigen` finds them by a dense eigensolve of an :math:`n_d \times n_d` matrix, :math:`n_d`
the states with a nonzero time constant, built from one sparse LU of the pencil at a real shift
(the resolvent form of the Schur complement, below); the dense generalised eigensolve of the
whole pencil (LAPACK's QZ) stays as the reference, ``method="dense"``.
A mode is electromechanical when the rotor angles and speeds hold at least
:data:`ELECTROMECHANICAL_SHARE` of its participation (on the IEEE 39-bus case they hold 10-20 %
of each of its ten electromechanical modes, the rest being mostly subtransient fluxes and
governor lags, and none of the others),
:math:`p_{ik} = |w_{ik}||v_{ik}| / \sum_i |w_{ik}||v_{ik}|` over the states. Its rotor-speed
mode shape, turned so that the machine that swings most has phase 0, splits the machines by the
sign of its real part into two coherent groups, each keeping the machines that swing at least
:data:`SWING_SHARE` of the largest swing; a machine that barely moves belongs to no group. (A side
whose machines all swing less than that keeps those swinging :data:`SWING_SHARE` of its own
largest: heavy equivalents of an external system swing little, e.g. the four 100 GW s machines
of NPCC's 0.480 Hz mode, at most 0.24 of its largest swing, which carry the counter-swing.) The
groups' kinetic energies (on each machine's own rating) give the two-group equivalent
:math:`E_\mathrm{eq} = E_1E_2/(E_1+E_2)` and :math:`B = E_2/(E_1+E_2)` of the screening core.

The eigensolve: a Schur complement in resolvent form
------------------------------------------------------
Order the variables as the :math:`n_d` with :math:`T_i \ne 0` (subscript d) and the rest
(subscript a: the algebraic variables and the zero-time-constant states), so that
:math:`E = \mathrm{diag}\,T = \mathrm{diag}(T_d, 0)` and
:math:`J = \begin{bmatrix} A & B \\ C & D \end{bmatrix}`. Where :math:`D` is invertible,
:math:`Jz = \lambda Ez` splits into :math:`z_a = -D^{-1}Cz_d` and
:math:`(A - BD^{-1}C)z_d = \lambda T_d z_d`: the finite eigenvalues are those of the Schur
complement :math:`S = T_d^{-1}(A - BD^{-1}C)`, all :math:`n_d` of them, since
:math:`\det(J - sE) = \det D\,\det(A - BD^{-1}C - sT_d)` is a polynomial of degree
:math:`n_d` in s; the pencil's other eigenvalues are infinite (:math:`Ez = 0`). But :math:`D` is
singular on ANDES's cases (IEEE 39: rank 509 of 529; the IEEE ST stabilisers' filters with
A1..A6 = 0 leave a state with a time constant tied to an algebraic equation of states only, a
part of index 2), so :math:`S` does not exist there. Its resolvent does, and needs only
:math:`J - \sigma E` invertible, :math:`\sigma` not an eigenvalue:
:math:`Jz = \lambda Ez \iff (J - \sigma E)^{-1}Ez = \nu z` with
:math:`\nu = 1/(\lambda - \sigma)`, and the infinite eigenvalues (with the chains above them
in a part of higher index) go to :math:`\nu = 0`. As :math:`E` is zero outside d,
:math:`(J - \sigma E)^{-1}E` has zero columns outside d; its nonzero eigenvalues are those of

.. math::

    M = \bigl[(J - \sigma E)^{-1}\bigr]_{dd}\,T_d \qquad (n_d \times n_d),

which is :math:`(S - \sigma I)^{-1}` where :math:`D` is invertible (the block inverse's
dd block is the inverse of the Schur complement of :math:`J - \sigma E`). So
:math:`\lambda = \sigma + 1/\nu` over the eigenvalues of :math:`M`, and those with
:math:`\nu = 0` (20 on IEEE 39, 8 on WECC, none on NPCC) come out beyond
:data:`INFINITE_PER_S` and are dropped, as the dense path drops its infinite ones.

*Right eigenvectors.* From :math:`My = \nu y`: :math:`z = (J - \sigma E)^{-1}Ez/\nu`, i.e.
:math:`z = [(J - \sigma E)^{-1}]_{:,d}\,T_d\,y/\nu` (its d part is :math:`y`).
*Left eigenvectors.* :math:`w^HJ = \lambda w^HE \iff w^H(J - \sigma E) = (\lambda - \sigma)w^HE`;
:math:`q = (J - \sigma E)^Hw = \overline{(\lambda - \sigma)}\,Ew` is zero outside d and
:math:`q_d^HM = \nu q_d^H`: :math:`q_d` is a left eigenvector of :math:`M`, and
:math:`w = (J - \sigma E)^{-H}q`, from the d rows of the inverse (solves with the transpose, by
its own sparse LU: SuperLU's transposed solve is the slower). Both are scaled to unit 2-norm,
as LAPACK's are in the dense path; what uses them (participation :math:`|w||v|` normalised,
shapes relative to a machine, residues :math:`(c^\top v)(w^Hb)/(w^HTv)`) does not depend on
their scale.

*The shift.* :math:`\sigma` is real (:data:`SHIFTS_PER_S`: the LU, :math:`M` and its
eigensolve in real arithmetic, conjugate pairs exact) and in the right half-plane: at least
1/s from every eigenvalue of a stable model, the angle reference's zero eigenvalue the nearest.
(At :math:`\sigma = 0`, that eigenvalue, IEEE 39's pairs come out with a backward error of
9e-4 and are refused.) An error :math:`\delta\nu` moves :math:`\lambda` by
:math:`|\lambda - \sigma|^2\,\delta\nu`: small for the modes of the electromechanical band,
:math:`|\lambda| < 2\pi \cdot 3` 1/s. Every eigenpair's backward error on the whole pencil,
:math:`\|Jz - \lambda Ez\| / ((\|J\|_F + |\lambda|\,\|E\|_F)\|z\|)` and the same for
:math:`w`, must be under :data:`BACKWARD_ERROR`, or the next shift is tried, and after the last
the dense path is used. Measured against the dense path: every finite eigenvalue of IEEE 39
(150) and NPCC (334) found, equal to 3e-12 (relative), the band's eigenvectors to 5e-11 (unit
2-norm, phase aligned); on WECC all 565, the 122 of the 0.05-3 Hz band equal to 4e-11 and the
16 electromechanical modes to 1.3e-12; the worst, 7e-7, is a double real eigenvalue at
-38.46 1/s (the two lead-lags of one ST2CUT stabiliser with one time constant: a Jordan block,
whose eigenvalue any backward-stable method finds only to about the square root of the
precision; both paths' backward errors there are under 5e-16).

Inter-area or local
-------------------
A mode is *inter-area* when it swings regions of the network against each other, *local* when
it swings machines against their neighbours inside a region [1]_. A region's centre of inertia
moves with the modal momentum of its machines, :math:`P_R = \sum_{i \in R} E_i\,\hat\omega_i`
(:math:`\hat\omega` the rotor-speed shape, :math:`E_i` the kinetic energy: a machine's angular
momentum in the swing, :math:`J_i\Delta\omega_i = 2E_i\Delta\omega_i/\omega_s^2`, is in
proportion). In a local mode the machines that swing cancel each other's momentum inside their
region, whose centre of inertia stays nearly still; in an inter-area mode each region swings as
a block. The *region share*

.. math::

    \rho = \sum_R \Bigl|\sum_{i \in R} E_i\,\hat\omega_i\Bigr| \Big/ \sum_i E_i|\hat\omega_i|

is 1 when every region swings as one and 0 when the mode leaves every region's centre of
inertia still; the mode is inter-area when :math:`\rho \ge` :data:`INTER_AREA_SHARE`.

The regions are the network's coherent regions by slow coherency [2]_: a network of
:math:`r` regions tied weakly to each other has :math:`r - 1` slow modes in which the regions
swing against each other, and the machines of a region move alike in all of them. So the
rotor-speed shapes of the :math:`r - 1` slowest electromechanical modes, with the rigid-body
mode, group the machines (:func:`coherent_regions`), and :math:`r` is the number of the case's
areas that hold a machine, at least 2 (:func:`region_count`). The case's areas say how many
regions its modeller saw; the slow modes say where their borders are: the two ANDES areas of
IEEE 39 each hold New England machines, while its coherent regions are the New York
equivalent (bus 39) and New England. Judged on the case's areas instead, IEEE 39's 1.234 Hz
mode (gens 31-32 against 35-36) would have :math:`\rho = 0.64`, NPCC's 0.806 Hz one 0.81.
The :math:`r - 1` slowest modes shape the regions, so a local mode among them (a machine on a
long radial line swinging slower than the areas) leans towards inter-area: the side of caution,
since ``advisor modes --write-case`` writes the inter-area modes for the screen. WECC's second
slowest mode (0.690 Hz) still comes out local at 0.29; IEEE 14 (``ieee14/ieee14_full.xlsx``, two
areas) has its slowest mode, 0.949 Hz, gen 8 against gen 2, inter-area at 0.90, though a 14-bus
network hardly has regions.

Measured region shares (ANDES 2.0; frequencies from the pencil, within 0.002 Hz of ANDES's EIG
on Kundur):

* Kundur's two-area case (``kundur/kundur_full.xlsx``): regions gens 1-2 and 3-4, its two
  areas. The 0.647 Hz mode (ζ 0.034, gens 1-2 against 3-4) 1.00, inter-area; the local modes
  of area 1 (1.108 Hz, gen 1 against gen 2) 0.14 and of area 2 (1.141 Hz, gen 3 against
  gen 4) 0.18. Kundur's book gives 0.64 Hz and about 1.1 Hz [1]_. The retired rule (the
  machines swinging a quarter of the largest holding half the kinetic energy) took the
  1.108 Hz mode for inter-area: gens 1-2 hold 51 %.
* IEEE 39 (``ieee39/ieee39_full.xlsx``): regions bus 39 and the other nine. The 0.641 Hz mode
  1.00, inter-area; the eight modes at 0.97-1.69 Hz 0.05-0.30.
* NPCC, 140 buses, 48 machines, six areas (``npcc/npcc.xlsx``): inter-area at 0.234 Hz (0.99,
  the machines of areas 4-5 against those of 1, 2, 3 and 6), 0.328, 0.353, 0.480, 0.614
  (0.98-1.00) and 0.658 Hz (0.54); the 38 modes at 0.81-2.89 Hz 0.00-0.40. No published
  eigenvalues of this ANDES case were found to compare with; ANDES's own EIG has every one of
  the pencil's 334 finite eigenvalues, to 1.5e-12 (on IEEE 39 and WECC it does not).
* WECC, 179 buses, 29 machines, three areas (``wecc/wecc_full.xlsx``): inter-area at 0.500 Hz
  (ζ 0.109; 0.92, machines at buses 5, 10, 44, 158, 161 of area 1 against eleven of area 2);
  the 15 modes at 0.69-1.67 Hz 0.03-0.30. This 179-bus reduction is not the real Western
  Interconnection, whose inter-area modes (north-south A and B, east-west, Montana: WECC Modes
  Review Group, *Modes of Inter-Area Power Oscillations in the Western Interconnection*, 2021)
  it is not tuned to.

Timings (``benchmarks/bench_network_scale.py``: two cores shared with other work, one BLAS
thread, as two OpenBLAS threads there wait on each other and take 5-40 times longer): the
reduced path takes 1.26 s on WECC (2 404 variables, n_d = 573) and 0.42 s on NPCC (1 744,
n_d = 334), where the dense QZ of the whole pencil took 211 s and 55 s (3-8 s on IEEE 39's 699);
``advisor modes`` (load and modes) takes 1.21 times ANDES's own load and eigenanalysis on WECC
and 1.13 times on NPCC.

References
----------
.. [1] P. Kundur, *Power System Stability and Control*, McGraw-Hill, 1994, sec. 12.2-12.3
   (participation factors, mode shapes; local and inter-area modes), example 12.6 (the
   two-area system).
.. [2] J. H. Chow (ed.), *Time-Scale Modeling of Dynamic Networks with Applications to Power
   Systems*, Springer, 1982 (slow coherency, the grouping algorithm).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from .model import NetworkModel

__all__ = [
    "BACKWARD_ERROR",
    "ELECTROMECHANICAL_SHARE",
    "INFINITE_PER_S",
    "INTER_AREA_SHARE",
    "SHIFTS_PER_S",
    "SWING_SHARE",
    "NetworkMode",
    "backward_error",
    "coherent_regions",
    "eigen",
    "electromechanical_modes",
    "modes_record",
    "region_count",
    "region_share",
]

#: Share of a mode's participation in rotor angles and speeds that makes it electromechanical.
ELECTROMECHANICAL_SHARE = 0.08
#: A machine swings in a mode (belongs to a group) when its rotor-speed amplitude is this share
#: of the largest.
SWING_SHARE = 0.25
#: Region share (modal momentum moving the regions' centres of inertia) of an inter-area mode.
INTER_AREA_SHARE = 0.5
#: An eigenvalue of larger modulus counts as infinite [1/s] (both paths of :func:`eigen`).
INFINITE_PER_S = 1e6
#: Real shifts of the resolvent [1/s], tried in turn by :func:`eigen` (module docstring).
SHIFTS_PER_S = (1.0, 2.7, 0.37)
#: Largest backward error of an eigenpair the reduced path accepts [-] (measured: under 1e-13
#: on IEEE 39, NPCC and WECC).
BACKWARD_ERROR = 1e-10


@dataclass(frozen=True)
class NetworkMode:
    """One electromechanical mode.

    Attributes
    ----------
    frequency_hz, damping_ratio : float
        :math:`f = \\Im\\lambda / 2\\pi` [Hz] and :math:`\\zeta = -\\Re\\lambda / |\\lambda|` [-].
    eigenvalue : complex
        :math:`\\lambda` [1/s].
    electromechanical_share : float
        Share of the participation in rotor angles and speeds [-].
    machine_participation : numpy.ndarray
        Per machine, the participation of its angle and speed [-], shape (G,).
    shape : numpy.ndarray of complex
        Rotor-speed mode shape, largest entry 1 at phase 0, shape (G,).
    groups : tuple of numpy.ndarray
        Machine indices of the two coherent groups (group 1 holds the largest swing); the
        machines that barely move (under :data:`SWING_SHARE` of the largest swing) are in
        neither.
    group_energy_j : tuple of float
        :math:`E_1, E_2` [J] of the groups' machines.
    kind : str
        ``inter-area`` or ``local``: ``inter-area`` when :attr:`region_share` is at least
        :data:`INTER_AREA_SHARE`.
    bus_shape : numpy.ndarray of complex
        Bus-angle mode shape, relative to the rotor angle of the machine that swings most, shape
        (B,): a bus swings with group 1 where its real part is positive.
    region_share : float
        Region share :math:`\\rho` [-]: the share of the mode's momentum that moves the
        centres of inertia of the network's coherent regions (module docstring); NaN when not
        computed.
    """

    frequency_hz: float
    damping_ratio: float
    eigenvalue: complex
    electromechanical_share: float
    machine_participation: NDArray
    shape: NDArray
    groups: tuple[NDArray, NDArray]
    group_energy_j: tuple[float, float]
    kind: str
    bus_shape: NDArray | None = None
    region_share: float = float("nan")

    @property
    def equivalent_energy_j(self) -> float:
        """:math:`E_\\mathrm{eq} = E_1E_2/(E_1+E_2)` [J]."""
        e1, e2 = self.group_energy_j
        return e1 * e2 / (e1 + e2)

    @property
    def participation_b(self) -> float:
        """:math:`B = E_2/(E_1+E_2)`, group 1's participation [-]."""
        e1, e2 = self.group_energy_j
        return e2 / (e1 + e2)


def eigen(model: NetworkModel, method: str = "reduced") -> tuple[NDArray, NDArray, NDArray]:
    """Finite eigenvalues of the pencil :math:`(J, \\mathrm{diag}\\,T)` with their left and
    right eigenvectors.

    Parameters
    ----------
    model : NetworkModel
        The linearised case.
    method : {"reduced", "dense"}
        ``reduced`` (default): the dense eigensolve of the :math:`n_d \\times n_d` resolvent
        :math:`M` from one sparse LU of :math:`J - \\sigma E` (module docstring), each
        eigenpair's backward error checked on the whole pencil; the next of
        :data:`SHIFTS_PER_S`, then the dense path, where it fails. ``dense``: LAPACK's QZ on the
        whole pencil, the reference.

    Returns
    -------
    lam : numpy.ndarray of complex
        The finite eigenvalues :math:`\\lambda_k` [1/s], shape (P,), in no particular order.
    left, right : numpy.ndarray of complex
        :math:`w_k` and :math:`v_k` over every variable (states then algebraic, as
        :attr:`NetworkModel.variable_names`), unit 2-norm, shape (n + m, P):
        :math:`w_k^HJ = \\lambda_k w_k^HE` and :math:`Jv_k = \\lambda_k Ev_k`.
    """
    if method == "dense":
        return _eigen_dense(model)
    if method != "reduced":
        raise ValueError(f"method must be 'reduced' or 'dense', not {method!r}")
    for shift in SHIFTS_PER_S:
        out = _eigen_resolvent(model, shift)
        if out is not None and np.all(backward_error(model, *out) <= BACKWARD_ERROR):
            return out
    return _eigen_dense(model)


def _eigen_dense(model: NetworkModel) -> tuple[NDArray, NDArray, NDArray]:
    """The reference: QZ on the whole pencil, its finite eigenvalues and unit eigenvectors."""
    a = model.jacobian.toarray()
    e = np.diag(model.time_constants)
    lam, left, right = la.eig(a, e, left=True, right=True)
    finite = np.isfinite(lam) & (np.abs(lam) < INFINITE_PER_S)
    return lam[finite], left[:, finite], right[:, finite]


def _eigen_resolvent(
    model: NetworkModel, shift_per_s: float
) -> tuple[NDArray, NDArray, NDArray] | None:
    """The finite eigenpairs from :math:`M = [(J - \\sigma E)^{-1}]_{dd}T_d` (module
    docstring); None when :math:`J - \\sigma E` is exactly singular (the shift is an
    eigenvalue)."""
    t = np.asarray(model.time_constants, float)
    dyn = np.flatnonzero(t != 0)
    size = t.size
    pencil = (model.jacobian - shift_per_s * sp.diags(t)).tocsc()
    try:  # the pencil and its transpose (SuperLU's transposed solve is slower than a second LU)
        lu, lu_t = spla.splu(pencil), spla.splu(pencil.T.tocsc())
    except RuntimeError:  # SuperLU: "Factor is exactly singular"
        return None
    unit = np.zeros((size, dyn.size))
    unit[dyn, np.arange(dyn.size)] = 1.0
    cols = lu.solve(unit)  # the inverse's columns d, (N, n_d)
    rows = lu_t.solve(unit)  # its rows d, transposed, (N, n_d)
    nu, q, y = la.eig(cols[dyn] * t[dyn], left=True, right=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = shift_per_s + 1.0 / nu
    finite = np.isfinite(lam) & (np.abs(lam) < INFINITE_PER_S)
    lam, nu, q, y = lam[finite], nu[finite], q[:, finite], y[:, finite]
    right = _real_times(cols, t[dyn, None] * y) / nu
    left = _real_times(rows, q)  # (J - sigma E)^-H q, J real
    right /= np.linalg.norm(right, axis=0)
    left /= np.linalg.norm(left, axis=0)
    return lam, left, right


def _real_times(a: NDArray, b: NDArray) -> NDArray:
    """``a @ b`` for a real ``a`` and a complex ``b``, in two real products (half the work)."""
    return a @ b.real + 1j * (a @ b.imag)


def backward_error(model: NetworkModel, lam: NDArray, left: NDArray, right: NDArray) -> NDArray:
    """Each eigenpair's backward error on the pencil, the larger of its right and left ones [-].

    :math:`\\eta = \\|Jv - \\lambda Ev\\|_2 / ((\\|J\\|_F + |\\lambda|\\,\\|E\\|_F)
    \\|v\\|_2)`, and the same for :math:`w^HJ - \\lambda w^HE`: the smallest relative change
    of :math:`(J, E)` that makes the pair exact (Higham and Higham, 1998), shape (P,).
    """
    jac = model.jacobian
    t = np.asarray(model.time_constants, float)[:, None]
    scale = spla.norm(jac) + np.abs(lam) * np.linalg.norm(t)
    out = []
    for vec, mat in ((right, jac), (left.conj(), jac.T)):
        res = np.linalg.norm(mat @ vec - (t * vec) * lam, axis=0)
        out.append(res / (scale * np.linalg.norm(vec, axis=0)))
    return np.maximum(*out)


def region_count(model: NetworkModel) -> int:
    """How many regions the machines are grouped into: the case's areas (ANDES ``Bus.area``)
    that hold a machine, at least 2."""
    area_of_bus = dict(zip(model.bus_ids, model.bus_area, strict=True))
    return max(len({str(area_of_bus[b]) for b in model.machine_bus}), 2)


def coherent_regions(slow_shapes: NDArray) -> NDArray:
    r"""Region of each machine from the slow modes' shapes (slow coherency, Chow's grouping).

    Parameters
    ----------
    slow_shapes : numpy.ndarray
        Real parts of the rotor-speed shapes of the :math:`r - 1` slowest modes, shape
        (G, r - 1) [-].

    Returns
    -------
    numpy.ndarray of int
        The region (0 to r - 1) of each machine, shape (G,).

    Notes
    -----
    With the rigid-body mode (every machine 1) the shapes form :math:`V`, (G, r). The reference
    machines are the pivots of a QR factorisation of :math:`V^T` with column pivoting (the r
    machines whose rows of :math:`V` are most independent, as Gaussian elimination with
    complete pivoting picks them in [2]_); each machine joins the reference whose column of
    :math:`V V_\mathrm{ref}^{-1}` is its largest (the rows of the references are the unit
    vectors).
    """
    shapes = np.asarray(slow_shapes, float).reshape(len(slow_shapes), -1)
    v = np.column_stack([np.ones(shapes.shape[0]), shapes])
    r = min(v.shape)
    _, _, piv = la.qr(v.T, pivoting=True)
    follow = v @ np.linalg.pinv(v[piv[:r]])
    return np.argmax(follow, axis=1)


def region_share(shape: NDArray, energy_j: NDArray, regions: NDArray) -> float:
    r""":math:`\rho = \sum_R |\sum_{i\in R} E_i\hat\omega_i| / \sum_i E_i|\hat\omega_i|` [-].

    Parameters
    ----------
    shape : numpy.ndarray of complex
        Rotor-speed mode shape, shape (G,).
    energy_j : numpy.ndarray
        Kinetic energy of each machine [J], shape (G,).
    regions : numpy.ndarray of int
        Region of each machine, shape (G,).
    """
    momentum = np.asarray(energy_j, float) * np.asarray(shape)
    total = float(np.abs(momentum).sum())
    if total <= 0:
        return 0.0
    per_region = [abs(momentum[regions == r].sum()) for r in np.unique(regions)]
    return float(sum(per_region)) / total


def _groups(shape: NDArray) -> tuple[NDArray, NDArray]:
    """Machines of group 1 (in phase with the largest swing) and group 2 that swing."""
    amp = np.abs(shape)
    out = []
    for side in (shape.real >= 0, shape.real < 0):
        if not side.any():
            return np.array([], dtype=int), np.array([], dtype=int)
        floor = SWING_SHARE * amp.max()
        if amp[side].max() < floor:  # heavy machines that swing little
            floor = SWING_SHARE * amp[side].max()
        out.append(np.flatnonzero(side & (amp >= floor)))
    return out[0], out[1]


def electromechanical_modes(
    model: NetworkModel, f_min_hz: float = 0.05, f_max_hz: float = 3.0, method: str = "reduced"
) -> list[NetworkMode]:
    """The electromechanical modes between ``f_min_hz`` and ``f_max_hz`` [Hz], by frequency
    (``method`` as :func:`eigen`'s)."""
    lam, left, right = eigen(model, method)
    n = model.n_states
    f = lam.imag / (2 * np.pi)
    keep = (f >= f_min_hz) & (f <= f_max_hz)
    found = []
    g = model.machine_energy_j
    for k in np.flatnonzero(keep):
        p = np.abs(left[:n, k]) * np.abs(right[:n, k])
        if p.sum() <= 0:
            continue
        p = p / p.sum()
        per_machine = p[model.machine_omega] + p[model.machine_delta]
        share = float(per_machine.sum())
        if share < ELECTROMECHANICAL_SHARE:
            continue
        shape = right[model.machine_omega, k]
        top = int(np.argmax(np.abs(shape)))
        bus_shape = right[model.bus_angle, k] / right[model.machine_delta[top], k]
        shape = shape / shape[top]  # largest swing 1 at phase 0
        one, two = _groups(shape)
        if two.size == 0:
            continue  # every machine in phase: not an oscillation between groups
        found.append((k, share, per_machine, shape, one, two, bus_shape))
    found.sort(key=lambda x: f[x[0]])
    slow = [x[3].real for x in found[: region_count(model) - 1]]
    regions = coherent_regions(np.column_stack(slow)) if slow else np.zeros(g.size, dtype=int)
    out = []
    for k, share, per_machine, shape, one, two, bus_shape in found:
        rho = region_share(shape, g, regions)
        out.append(
            NetworkMode(
                frequency_hz=float(f[k]),
                damping_ratio=float(-lam[k].real / abs(lam[k])),
                eigenvalue=complex(lam[k]),
                electromechanical_share=share,
                machine_participation=per_machine,
                shape=shape,
                groups=(one, two),
                group_energy_j=(float(g[one].sum()), float(g[two].sum())),
                kind="inter-area" if rho >= INTER_AREA_SHARE else "local",
                bus_shape=bus_shape,
                region_share=rho,
            )
        )
    return out


def modes_record(model: NetworkModel, modes: list[NetworkMode]) -> dict:
    """The modes of ``model`` as plain JSON values (``advisor modes --format json``).

    Returns
    -------
    dict
        ``model`` (its source), ``sha256``, ``modes``, ``machines`` (names) and
        ``machine_buses``. Each mode: its index ``mode``, ``frequency_hz``, ``damping_ratio``,
        ``kind``, ``electromechanical_share``, the buses of the machines of each coherent group
        (``group_1_buses``, ``group_2_buses``), their energies and the two-group equivalent's
        [GW s] (``group_1_energy_gws``, ``group_2_energy_gws``, ``equivalent_energy_gws``),
        ``participation_b`` and the rotor-speed ``shape``, per machine its magnitude [-] and
        phase [degrees].
    """
    rows = [
        {
            "mode": i,
            "frequency_hz": m.frequency_hz,
            "damping_ratio": m.damping_ratio,
            "kind": m.kind,
            "electromechanical_share": m.electromechanical_share,
            "group_1_buses": [str(b) for b in model.machine_bus[m.groups[0]]],
            "group_2_buses": [str(b) for b in model.machine_bus[m.groups[1]]],
            "group_1_energy_gws": m.group_energy_j[0] / 1e9,
            "group_2_energy_gws": m.group_energy_j[1] / 1e9,
            "equivalent_energy_gws": m.equivalent_energy_j / 1e9,
            "participation_b": m.participation_b,
            "shape": [[float(abs(z)), float(np.degrees(np.angle(z)))] for z in m.shape],
        }
        for i, m in enumerate(modes)
    ]
    return {
        "model": model.source,
        "sha256": model.sha256,
        "modes": rows,
        "machines": list(model.machine_names),
        "machine_buses": [str(b) for b in model.machine_bus],
    }
