"""Tests that kill the seeded bugs of issue 14, each against a reference sharing no package code.

The references are the paper's equations typed out in :mod:`tests.paper_reference` (square-wave
line, eq. 5, eqs. 8-9, the harmonic extension, the two-area swing equations integrated by
scipy's ``solve_ivp``) and a brute-force enumeration of whole sizes for the optimiser. Each
mutation below was seeded on a scratch copy of the package (``cp -r advisor /tmp/mut/advisor``,
run with ``PYTHONPATH=/tmp/mut``); with it, the test named fails, and without it, it passes.

=================================================  ===============================================
seeded bug (one-line mutation)                     test that fails with it
=================================================  ===============================================
harmonic amplitude without its 1/n:                ``test_lines_are_the_paper_square_wave_line_
``forcing.harmonic_amplitude_w`` returns           times_eq5``, ``test_resonant_floors_follow_
``2/pi * swing * sin_n_pi_d(n, d)`` (no ``/ n``)   the_harmonic_extension``
harmonics counted 1..N-1: ``forcing.               ``test_envelope_counts_harmonics_1_to_n``
harmonic_orders`` returns ``np.arange(1, N)``
harmonics counted 1..N+1 in ``Study``:             ``test_envelope_counts_harmonics_1_to_n``
``harmonics=harmonic_orders(case.harmonics + 1)``
in ``Study.from_case``
the verdict made strict: ``screen._verdict``       ``test_verdict_at_exactly_the_limit_is_safe``
uses ``deviation_hz < limit_hz``
the optimiser's rows allowed to 1.001 x the        ``test_optimiser_meets_the_brute_force_
limit: ``discrete.Programme._highs_lp`` sets       optimum_where_the_limit_binds``; also
the rows' right-hand side to                       ``tests/test_optimize.py::test_optimiser_
``units * 1.001``                                  matches_enumeration[binds|schedule]``
                                                   (re-checked 2026-12-17)
wrong sign of the second group's participation:    ``test_jobs_on_opposite_sides_of_the_mode_
``grid.participations_from_groups`` uses           drive_it_in_antiphase``
``one * (e2 / total) + two * (e1 / total)``
=================================================  ===============================================
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from advisor import optimize, screen
from advisor.case import case_from_dict
from advisor.coefficients import Study
from advisor.criterion import resonant_floors_gpus
from advisor.screen import _verdict
from advisor.simulate import simulate
from tests import paper_reference as ref
from tests.conftest import two_area_data

#: A duty at which none of the harmonics 1..10 vanishes: sin(n pi 0.73) = 0 needs 0.73 n whole,
#: first at n = 100 (at the paper's d = 0.8 the 5th and 10th vanish and hide a miscount).
DUTY = 0.73


def case_at(**job):
    data = two_area_data(rule=job.pop("rule", "line"), harmonics=job.pop("harmonics", 10))
    data["jobs"][0].update(job)
    return case_from_dict(data)


@pytest.mark.parametrize("period_s", [1 / 0.6, 2.3, 4.7])
def test_lines_are_the_paper_square_wave_line_times_eq5(period_s):
    """Every line's per-GPU deviation is a_n(d) of the square wave (Sec. III-D) times eq. (5) at
    n/T, with a_n = (2/(n pi)) dP |sin(n pi d)| written out in the test; no line vanishes at
    d = 0.73, so an amplitude without its 1/n is off by n on lines 2..10."""
    study = Study.from_case(case_at(iteration_period_s=period_s, duty=DUTY))
    f_hz, c_hz = study.coefficients()
    expected = ref.per_gpu_lines_hz(period_s, DUTY, 10, ref.FK_HZ, 0.03)
    assert np.all(expected > 0)
    assert f_hz[0, 0, 0] == pytest.approx(np.arange(1, 11) / period_s, rel=1e-12)
    assert c_hz[0, 0, 0] == pytest.approx(expected, rel=1e-9)


def test_resonant_floors_follow_the_harmonic_extension():
    """Sec. III-D: harmonic n on resonance allows N*_n = [n sin(pi d)/|sin(n pi d)|] N*_min, with
    N*_min eq. (9) written out at the fundamental amplitude a = (2/pi) dP sin(pi d)."""
    study = Study.from_case(case_at(duty=DUTY))
    floors = resonant_floors_gpus(study)[0, 0, 0]
    a_w = 2 / math.pi * ref.SWING_W * math.sin(math.pi * DUTY)
    n_min = ref.n_star_min_eq9(ref.FK_HZ, 0.03, 0.050, a_w)
    n = np.arange(1, 11)
    expected = n * math.sin(math.pi * DUTY) / np.abs(np.sin(n * math.pi * DUTY)) * n_min
    assert floors == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("harmonics", [1, 3, 10])
@pytest.mark.parametrize("period_s", [1 / 0.6, 3.1])
def test_envelope_counts_harmonics_1_to_n(harmonics, period_s):
    """Under ``envelope`` the job's deviation is N sum_{n=1..H} a_n G(n/T) (the sum written out
    in the test from the paper's line and eq. 5): counting 1..H-1 or 1..H+1 moves it, since no
    harmonic vanishes at d = 0.73. N* under the rule is the limit over the per-GPU sum."""
    n_gpu = 40_000
    case = case_at(
        rule="envelope",
        harmonics=harmonics,
        iteration_period_s=period_s,
        duty=DUTY,
        gpus=n_gpu,
    )
    row = screen(case).jobs.iloc[0]
    per_gpu = ref.per_gpu_lines_hz(period_s, DUTY, harmonics, ref.FK_HZ, 0.03).sum()
    assert row["deviation_mhz"] == pytest.approx(n_gpu * per_gpu * 1e3, rel=1e-9)
    assert row["n_star_harmonic"] == pytest.approx(0.050 / per_gpu, rel=1e-9)
    assert row["n_star"] == pytest.approx(
        ref.n_star_eq8(period_s, ref.FK_HZ, 0.03, 0.050, ref.line_amplitude_w(1, DUTY)), rel=1e-9
    )


def test_verdict_at_exactly_the_limit_is_safe():
    """The README's rule is deviation <= limit: the same float is safe, the next one up is not."""
    limit = 0.050
    at = np.array([limit, np.nextafter(limit, 1.0), np.nextafter(limit, 0.0)])
    assert _verdict(at, limit).tolist() == ["safe", "unsafe", "safe"]


@pytest.mark.parametrize("rule", ["line", "envelope"])
def test_one_gpu_above_n_star_is_unsafe(rule):
    """N* from the paper (eq. 8 with the harmonic extension: min over n of the limit over line
    n's per-GPU deviation; under ``envelope`` the limit over their sum): floor(N*) passes,
    floor(N*) + 1 fails."""
    period_s = 2.3
    lines = ref.per_gpu_lines_hz(period_s, DUTY, 10, ref.FK_HZ, 0.03)
    n_star = 0.050 / (lines.max() if rule == "line" else lines.sum())
    for n_gpu, verdict in ((math.floor(n_star), "safe"), (math.floor(n_star) + 1, "unsafe")):
        case = case_at(rule=rule, iteration_period_s=period_s, duty=DUTY, gpus=n_gpu)
        assert screen(case).jobs.iloc[0]["verdict"] == verdict, n_gpu


def optimiser_case() -> dict:
    """Two jobs on the paper's grid under ``envelope``, observed in area 1 (one row). Job a
    (area 1, priority 2) requests the resonant period; job b (area 2, priority 0.5) a period
    off it. The request does not fit; a changed schedule of a and a cut of b do."""
    data = two_area_data(rule="envelope")
    data["sites"]["ny"] = {"area": "area2", "efficiency": 0.9}
    data["jobs"] = [
        {
            "name": "a",
            "site": "bus12",
            "gpus": 200_000,
            "priority": 2.0,
            "iteration_period_s": 1 / 0.6,
            "duty": 0.8,
            "schedule": {
                "kind": "options",
                "options": [
                    {"iteration_period_s": 2.7, "duty": 0.8, "throughput": 0.95},
                    {"iteration_period_s": 3.3, "duty": 0.75, "throughput": 0.9},
                ],
            },
        },
        {
            "name": "b",
            "site": "ny",
            "gpus": 500_000,
            "min_gpus": 10_000,
            "priority": 0.5,
            "iteration_period_s": 2.0,
            "duty": 0.7,
            "schedule": {
                "kind": "options",
                "options": [{"iteration_period_s": 4.1, "duty": 0.6, "throughput": 0.97}],
            },
        },
    ]
    return data


B2 = ref.E1_J / (ref.E1_J + ref.E2_J)  # |b| of area 2, observed from area 1: E1/(E1+E2)


def per_gpu_envelope_hz(area: int, period_s: float, duty: float) -> float:
    """The paper's per-GPU envelope (sum of lines 1..10) of a job in ``area``, seen in area 1."""
    b_inj = ref.B if area == 1 else B2
    return float(ref.per_gpu_lines_hz(period_s, duty, 10, ref.FK_HZ, 0.03, b_inj=b_inj).sum())


def brute_force_optimum(data: dict) -> tuple[float, tuple]:
    """Best sum p min(1, theta) N over every option pair and every whole size of job a (job b
    then as large as the one row allows), from the paper's per-GPU deviations [GPU-weighted]."""
    limit = data["max_deviation_mhz"] * 1e-3
    jobs = data["jobs"]
    areas = [1, 2]
    choices = []
    for job in jobs:
        opts = [(job["iteration_period_s"], job["duty"], 1.0)]
        opts += [
            (o["iteration_period_s"], o["duty"], o["throughput"])
            for o in job["schedule"]["options"]
        ]
        choices.append(opts)
    best, where = -math.inf, None
    for (ta, da, tha), (tb, db, thb) in itertools.product(*choices):
        ca, cb = per_gpu_envelope_hz(areas[0], ta, da), per_gpu_envelope_hz(areas[1], tb, db)
        na = np.arange(jobs[0].get("min_gpus", 0), jobs[0]["gpus"] + 1, dtype=float)
        nb = np.minimum(jobs[1]["gpus"], np.floor((limit - ca * na) / cb))
        ok = (nb >= jobs[1]["min_gpus"]) & (ca * na + cb * nb <= limit)
        value = jobs[0]["priority"] * min(1, tha) * na + jobs[1]["priority"] * min(1, thb) * nb
        value = np.where(ok, value, -np.inf)
        i = int(np.argmax(value))
        if value[i] > best:
            best, where = float(value[i]), ((ta, da, int(na[i])), (tb, db, int(nb[i])))
    return best, where


def test_optimiser_meets_the_brute_force_optimum_where_the_limit_binds():
    """The limit binds (the request exceeds it; at the optimum job b is cut below its request),
    and only a changed schedule of job a fits at full size. The plan's deviation, recomputed from
    the paper's equations at its schedules, is within the limit to 1e-9, and its objective is the
    brute-force optimum to within one GPU of each job's value (the two sides' floats may put a
    boundary GPU on either side)."""
    data = optimiser_case()
    limit = data["max_deviation_mhz"] * 1e-3
    ask = 200_000 * per_gpu_envelope_hz(1, 1 / 0.6, 0.8) + 500_000 * per_gpu_envelope_hz(
        2, 2.0, 0.7
    )
    assert ask > limit  # the request does not fit: no "request fits" shortcut
    best, ((ta, _, na), (_, _, nb)) = brute_force_optimum(data)
    assert ta != 1 / 0.6  # a moves off resonance
    assert na == 200_000  # and keeps its size
    assert 10_000 < nb < 500_000  # the limit cuts b

    result = optimize(case_from_dict(data), remedies=False)
    assert result.status == "optimal"
    plan = result.plan.set_index("job")
    deviation = sum(
        plan.loc[name, "n_gpu"]
        * per_gpu_envelope_hz(area, plan.loc[name, "iteration_period_s"], plan.loc[name, "duty"])
        for name, area in (("a", 1), ("b", 2))
    )
    assert deviation <= limit * (1 + 1e-9)
    one_gpu_each = sum(job["priority"] for job in data["jobs"])
    assert abs(result.objective - best) <= one_gpu_each


def test_jobs_on_opposite_sides_of_the_mode_drive_it_in_antiphase():
    """Two equal jobs in phase, one in each area: the relative angle is forced by
    (omega_s/2)(P/E1 - P/E2) (two-area swing equations, derivation in tests/paper_reference), so
    area 1 sees (E2/E) (1/E1 - 1/E2) of a lone job's E2/E/E1 - much less than the sum. The
    package's simulation is compared with scipy's solve_ivp of those equations."""
    t, d, n = 1 / 0.6, 0.8, 60_000
    data = two_area_data()
    data["sites"]["ny"] = {"area": "area2", "efficiency": 0.9}
    data["observe"] = ["area1", "area2"]
    data["jobs"][0].update(gpus=n, iteration_period_s=t, duty=d)
    data["jobs"].append(
        dict(data["jobs"][0], name="other", site="ny", gpus=n, iteration_period_s=t, duty=d)
    )
    duration = 60.0
    res = simulate(case_from_dict(data), duration_s=duration).results.set_index("area")
    jobs = [{"area": area, "power_w": n * ref.SWING_W, "period_s": t, "duty": d} for area in (1, 2)]
    expected = ref.two_area_response(jobs, duration, ref.FK_HZ, 0.03)
    for o, area in enumerate(("area1", "area2")):
        assert res.loc[area, "peak_mhz"] == pytest.approx(expected["peak_hz"][o] * 1e3, rel=1e-6)
        assert res.loc[area, "steady_peak_mhz"] == pytest.approx(
            expected["steady_peak_hz"][o] * 1e3, rel=1e-6
        )
    # and the antiphase is real: the pair drives area 1 less than the area-1 job alone
    alone = ref.two_area_response(jobs[:1], duration, ref.FK_HZ, 0.03)
    assert expected["peak_hz"][0] < 0.5 * alone["peak_hz"][0]
