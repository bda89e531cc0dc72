"""The reduced eigen path (a sparse LU of the pencil at a shift, a dense eigensolve of n_d states)
against the dense generalised eigensolve of the whole pencil, ANDES's EIG on NPCC and ARPACK on
WECC.

References, from outside the reduced path:

* LAPACK's QZ on the whole pencil ``(J, diag T)`` (``eigen(model, "dense")``, the path the
  modes came from before): every finite eigenvalue, left and right eigenvectors.
* The pencil itself: an eigenpair is exact for a pencil within its backward error
  ``||J v - lam T v|| / ((||J||_F + |lam| ||T||) ||v||)`` (Higham and Higham, *Structured
  backward error and condition of generalized eigenvalue problems*, SIAM J. Matrix Anal. Appl.
  20(2), 1998), computed here on the dense matrices with numpy, not by the code under test.
* On NPCC, ANDES's own EIG (its reduced state matrix has the pencil's spectrum there).
* On WECC, where the dense solve takes minutes: ARPACK (scipy ``eigs``) in shift-invert mode on
  the whole sparse pencil, ``(J - s T)^-1 T x = nu x``, at complex shifts across the band.

Tolerances: eigenvalues to 1e-8 (relative; the issue's requirement; measured 3e-12 against the
dense path on IEEE 39 and NPCC, 1.5e-12 against ANDES on NPCC and against ARPACK on WECC), unit
eigenvectors with aligned phase to 1e-7 (measured 5e-11: an eigenvector moves by about eps
times its condition over the gap to the next eigenvalue, and the electromechanical modes are
well apart), backward errors to 1e-12 (LAPACK's are a few times eps; measured under 3e-14).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.optimize import linear_sum_assignment

pytest.importorskip("andes")  # installed with the extra, as CI does

from advisor.network import load_network, modal_response
from advisor.network import modes as network_modes
from advisor.network.modes import eigen, electromechanical_modes

pytestmark = pytest.mark.network
IEEE39 = "ieee39/ieee39_full.xlsx"
EIG_REL = 1e-8
VEC = 1e-7
BAND_HZ = (0.05, 3.0)


@pytest.fixture(scope="module")
def ieee39():
    """The model, its dense eigensolution and its modes from it (the QZ once: about 3 s)."""
    model = load_network(IEEE39)
    dense = eigen(model, method="dense")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(network_modes, "eigen", lambda m, method: dense)
        modes = electromechanical_modes(model, method="dense")
    return model, dense, modes


def _no_dense(model):
    raise AssertionError("the reduced path fell back to the dense eigensolve")


@pytest.fixture
def reduced_only(monkeypatch):
    """``fn(model)`` (default :func:`eigen`) by the reduced path, with the dense fallback made
    to fail: a result that is only right because the backward-error check fell back to the
    dense path does not pass."""

    def run(model, fn=eigen):
        with monkeypatch.context() as mp:
            mp.setattr(network_modes, "_eigen_dense", _no_dense)
            return fn(model)

    return run


def _match(reference, got):
    """One-to-one pairing of two sets of eigenvalues (least total relative distance); the
    largest relative distance |a - b| / max(|a|, 1) [-] and the pairs' indices."""
    ref, new = np.asarray(reference), np.asarray(got)
    cost = np.abs(ref[:, None] - new[None, :]) / np.maximum(np.abs(ref), 1.0)[:, None]
    i, j = linear_sum_assignment(cost)
    return float(cost[i, j].max()), i, j


def _aligned(a, b):
    """||a - c b|| for unit vectors, c the unit phase that brings b onto a."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    c = np.vdot(b, a)
    return float(np.linalg.norm(a - b * c / abs(c)))


def _band(lam):
    f = lam.imag / (2 * np.pi)
    return np.flatnonzero((f >= BAND_HZ[0]) & (f <= BAND_HZ[1]))


def test_every_finite_eigenvalue_of_the_pencil_is_found(ieee39, reduced_only):
    # the dense QZ's finite eigenvalues (150 of 699: 170 states with a time constant, 20 of
    # them tied by the stabilisers' filters to algebraic equations) are the reduced path's
    model, (lam_d, _, _), _ = ieee39
    lam, _, _ = reduced_only(model)
    assert lam.size == lam_d.size == 150
    worst, _, _ = _match(lam_d, lam)
    assert worst < EIG_REL


def test_eigenvectors_equal_the_dense_pencils_in_the_band(ieee39, reduced_only):
    model, (lam_d, left_d, right_d), _ = ieee39
    lam, left, right = reduced_only(model)
    _, i, j = _match(lam_d, lam)
    pair = dict(zip(i, j, strict=True))
    band = _band(lam_d)
    assert band.size >= 20  # the ten machines' modes and the governors' and exciters'
    for k in band:
        assert _aligned(right_d[:, k], right[:, pair[k]]) < VEC
        assert _aligned(left_d[:, k], left[:, pair[k]]) < VEC


def test_eigenpairs_satisfy_the_pencil(ieee39, reduced_only):
    # independent of both paths: J v = lam T v and w^H J = lam w^H T on the dense matrices
    model, _, _ = ieee39
    lam, left, right = reduced_only(model)
    a = model.jacobian.toarray()
    t = model.time_constants
    scale = np.linalg.norm(a) + np.abs(lam) * np.linalg.norm(t)
    res_right = np.linalg.norm(a @ right - t[:, None] * right * lam, axis=0)
    res_left = np.linalg.norm(left.conj().T @ a - (left.conj() * t[:, None]).T * lam[:, None],
                              axis=1)  # fmt: skip
    assert np.max(res_right / scale) < 1e-12
    assert np.max(res_left / scale) < 1e-12
    # and they are the unit vectors the dense path gives
    assert np.allclose(np.linalg.norm(right, axis=0), 1.0, rtol=1e-12)
    assert np.allclose(np.linalg.norm(left, axis=0), 1.0, rtol=1e-12)


def test_electromechanical_modes_equal_the_dense_pencils(ieee39, reduced_only):
    # what advisor modes reports: frequencies, damping, participations, shapes, groups, kinds
    model, _, dense = ieee39
    got = reduced_only(model, electromechanical_modes)
    assert len(got) == len(dense) == 9
    for a, b in zip(dense, got, strict=True):
        assert abs(b.eigenvalue - a.eigenvalue) < EIG_REL * abs(a.eigenvalue)
        assert b.damping_ratio == pytest.approx(a.damping_ratio, rel=EIG_REL)
        assert np.max(np.abs(b.machine_participation - a.machine_participation)) < VEC
        assert b.electromechanical_share == pytest.approx(a.electromechanical_share, abs=VEC)
        assert np.max(np.abs(b.shape - a.shape)) < VEC  # both: largest swing 1 at phase 0
        assert np.max(np.abs(b.bus_shape - a.bus_shape)) < VEC
        assert [g.tolist() for g in b.groups] == [g.tolist() for g in a.groups]
        assert b.region_share == pytest.approx(a.region_share, abs=VEC)
        assert b.kind == a.kind


def test_modal_response_equals_the_dense_pencils(ieee39, reduced_only):
    # the residues (c v)(w^H b)/(w^H T v) use the left vectors' scale against the right ones':
    # the partial fractions from either path are one response, and the direct solves'
    model, eig_d, _ = ieee39
    eig_r = reduced_only(model)
    areas = {"ny": [9], "ne": list(range(9))}
    dense = modal_response(model, 12, [12, 16], areas, eig=eig_d)
    got = modal_response(model, 12, [12, 16], areas, eig=eig_r)
    f = np.geomspace(0.05, 10.0, 200)
    h_d, h = dense(f), got(f)
    assert np.max(np.abs(h - h_d) / np.abs(h_d)) < 1e-8
    assert got.check_error < 1e-8


@pytest.mark.slow  # 6-7 s: the fallback paths, not the physics
def test_a_bad_reduced_result_falls_back_to_the_dense_path(ieee39, monkeypatch):
    # an eigenpair the pencil does not satisfy (here: every eigenvalue's real part turned)
    # fails the backward-error check at every shift, and the dense path answers
    model, dense, _ = ieee39
    real = network_modes._eigen_resolvent
    shifts = []

    def wrong(m, shift):
        shifts.append(shift)
        lam, left, right = real(m, shift)
        return -lam.conj(), left, right

    monkeypatch.setattr(network_modes, "_eigen_resolvent", wrong)
    monkeypatch.setattr(network_modes, "_eigen_dense", lambda m: dense)
    assert eigen(model) is dense
    assert shifts == list(network_modes.SHIFTS_PER_S)


@pytest.mark.slow  # 6-7 s: the fallback paths, not the physics
def test_a_shift_at_an_eigenvalue_moves_to_the_next(ieee39, reduced_only, monkeypatch):
    # sigma = 0 is the angle reference's zero eigenvalue (the dense path's smallest: 7e-14):
    # J - 0 T is numerically singular and the pairs from it fail the backward-error check
    # (measured 9e-4; its second smallest eigenvalue came out 0.144 for 0.154), so the next
    # shift answers
    model, (lam_d, _, _), _ = ieee39
    assert np.min(np.abs(lam_d)) < 1e-8
    at_zero = network_modes._eigen_resolvent(model, 0.0)
    assert at_zero is None or network_modes.backward_error(model, *at_zero).max() > 1e-6
    monkeypatch.setattr(network_modes, "SHIFTS_PER_S", (0.0, 1.0))
    lam, _, _ = reduced_only(model)
    assert _match(lam_d, lam)[0] < EIG_REL


def _by_hand(model, shift_per_s=None):
    """A pencil worked by hand, on ``model``'s other fields: an oscillator (p, q; T = 1, 2 s)
    with k = (2 pi 0.7)^2 1/s^2, c = 2 zeta sqrt(k), zeta = 0.1, and a filter of index 2 on p
    (u' = w, 0 = p - u: the algebraic block D = [0] is singular, as the IEEE ST stabilisers'
    filters make it on IEEE 39)::

        lam p = q,  2 lam q = -2 k p - 2 c q,  lam u = w,  0 = p - u

    so lam^2 + c lam + k = 0, v = (1, lam, 1, lam); u and w follow p, and the pencil's other
    eigenvalues (n_d = 3 states with a time constant, 2 finite) are infinite."""
    import dataclasses

    k = (2 * np.pi * 0.7) ** 2
    c = 2 * 0.1 * np.sqrt(k)
    jac = sp.csc_matrix(
        np.array([[0, 1, 0, 0], [-2 * k, -2 * c, 0, 0], [0, 0, 0, 1], [1, 0, -1, 0]], float)
    )
    t = np.array([1.0, 2.0, 1.0, 0.0])
    small = dataclasses.replace(model, jacobian=jac, time_constants=t, n_states=3)
    lam = np.roots([1.0, c, k])
    return small, lam


def test_a_pencil_by_hand_with_a_singular_algebraic_block(ieee39, reduced_only):
    model, _, _ = ieee39
    small, expect = _by_hand(model)
    lam, left, right = reduced_only(small)
    assert lam.size == 2
    assert _match(expect, lam)[0] < 1e-12
    for k in range(2):
        assert _aligned(right[:, k], np.array([1, lam[k], 1, lam[k]])) < 1e-12
        # the left eigenvector by its definition: w^H J = lam w^H T
        w = left[:, k]
        res = w.conj() @ small.jacobian.toarray() - lam[k] * w.conj() * small.time_constants
        assert np.linalg.norm(res) < 1e-12 * np.linalg.norm(small.jacobian.toarray())
        # and it is no null vector of the pencil's normalisation: w^H T v != 0
        assert abs(w.conj() @ (small.time_constants * right[:, k])) > 1e-3


def test_a_shift_exactly_at_an_eigenvalue_is_skipped(ieee39, reduced_only, monkeypatch):
    # sigma = -1 on the pencil J = diag(-1, -2), T = (1, 1): J - sigma T has a zero pivot,
    # SuperLU says "exactly singular", and the next shift answers: -1 and -2
    import dataclasses

    model, _, _ = ieee39
    small = dataclasses.replace(
        model, jacobian=sp.csc_matrix(np.diag([-1.0, -2.0])), time_constants=np.ones(2),
        n_states=2,
    )  # fmt: skip
    assert network_modes._eigen_resolvent(small, -1.0) is None
    monkeypatch.setattr(network_modes, "SHIFTS_PER_S", (-1.0, 1.0))
    lam, _, _ = reduced_only(small)
    assert _match(np.array([-1.0, -2.0]), lam)[0] < 1e-14


def test_unknown_method():
    with pytest.raises(ValueError, match="'reduced' or 'dense'"):
        eigen(None, method="qz")


# ---- NPCC (140 buses, 48 machines) against the dense path; WECC against ARPACK -------------


@pytest.mark.slow  # the dense QZ of NPCC's 1 744 variables: 55 s CPU, 85-126 s wall here
def test_npcc_reduced_equals_dense(reduced_only):
    model = load_network("npcc/npcc.xlsx")
    lam_d, left_d, right_d = eigen(model, method="dense")
    lam, left, right = reduced_only(model)
    assert lam.size == lam_d.size == 334
    worst, i, j = _match(lam_d, lam)
    assert worst < EIG_REL
    pair = dict(zip(i, j, strict=True))
    for k in _band(lam_d):
        assert _aligned(right_d[:, k], right[:, pair[k]]) < VEC
        assert _aligned(left_d[:, k], left[:, pair[k]]) < VEC
    # the modes from either: six coherent regions from the five slowest modes' shapes, so each
    # mode's kind and groups rest on several modes' eigenvectors together
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(network_modes, "eigen", lambda m, method: (lam_d, left_d, right_d))
        dense = electromechanical_modes(model)
    got = reduced_only(model, electromechanical_modes)
    assert len(got) == len(dense) == 44
    for a, b in zip(dense, got, strict=True):
        assert abs(b.eigenvalue - a.eigenvalue) < EIG_REL * abs(a.eigenvalue)
        assert np.max(np.abs(b.shape - a.shape)) < VEC
        assert np.max(np.abs(b.machine_participation - a.machine_participation)) < VEC
        assert [g.tolist() for g in b.groups] == [g.tolist() for g in a.groups]
        assert b.region_share == pytest.approx(a.region_share, abs=VEC)
        assert b.kind == a.kind


@pytest.mark.slow  # 5-17 s: NPCC's load and ANDES's own
def test_npcc_reduced_equals_andes_eig(reduced_only):
    # on NPCC ANDES's reduced state matrix has the pencil's spectrum (on IEEE 39 and WECC it
    # does not: zero and +1.0 1/s eigenvalues that simulation contradicts, the notes'
    # spurious modes): each of its 334 eigenvalues is one of the reduced path's, to 1e-8
    # (measured 1.5e-12)
    import logging
    import warnings

    import andes

    andes.config_logger(stream_level=logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ss = andes.load(
            andes.get_case("npcc/npcc.xlsx"), setup=True, no_output=True, default_config=True
        )
        ss.PFlow.run()
        ss.TDS.init()
        ss.EIG.run()
    mu = np.asarray(ss.EIG.mu).ravel()
    lam, _, _ = reduced_only(load_network("npcc/npcc.xlsx"))
    assert lam.size == mu.size == 334
    assert _match(mu, lam)[0] < EIG_REL


@pytest.mark.slow  # 7-45 s: WECC's load, the reduced path and six ARPACK runs
def test_wecc_band_against_arpack_on_the_whole_pencil(reduced_only):
    # ARPACK's eight eigenvalues nearest each shift -0.3 + j 2 pi f (f = 0.4 ... 1.9 Hz) of the
    # whole sparse pencil: each is one of the reduced path's (1e-8), with its right eigenvector,
    # and no eigenvalue of the reduced path inside the disc ARPACK covered is missing from
    # ARPACK's; every electromechanical mode lies in one of the discs. (A shift near 0.1 Hz,
    # among the slow governor modes, takes ARPACK minutes: the band's modes start at 0.5 Hz.)
    model = load_network("wecc/wecc_full.xlsx")
    lam, _, right = reduced_only(model)
    em = electromechanical_modes(model)
    assert len(em) >= 10
    jac, t = model.jacobian.tocsc(), model.time_constants
    covered = np.zeros(len(em), dtype=bool)
    for f in np.arange(0.4, 2.0, 0.3):
        s = -0.3 + 2j * np.pi * f
        lu = spla.splu((jac - s * sp.diags(t)).tocsc())
        op = spla.LinearOperator(
            jac.shape, matvec=lambda x, lu=lu: lu.solve((t * x.ravel()).astype(complex)),
            dtype=complex,
        )  # fmt: skip
        nu, vecs = spla.eigs(op, k=8, ncv=40, tol=1e-14, maxiter=5000)
        found = s + 1.0 / nu
        for val, vec in zip(found, vecs.T, strict=True):
            j = int(np.argmin(np.abs(lam - val)))
            assert abs(lam[j] - val) < EIG_REL * abs(val)
            assert _aligned(vec, right[:, j]) < VEC
        radius = np.abs(found - s).max()
        inside = lam[np.abs(lam - s) < 0.999 * radius]
        assert all(np.min(np.abs(found - x)) < EIG_REL * abs(x) for x in inside)
        covered |= np.array([abs(m.eigenvalue - s) < 0.999 * radius for m in em])
    assert covered.all()
