"""Safe windows vectorised over jobs (issue 16) against the loop over jobs they replaced.

The reference below is ``instructions.safe_windows`` as it stood before issue 16 (commit
72b0401): one scan and one :func:`advisor.criterion.danger_bands` per job, written out here
with its own budget and duty model. The vectorised windows run the same search per job, only
with their evaluations batched, so the windows are expected to the bit; the check allows what
a different bracketing would (the edges are midpoints of brackets at most ``BAND_XTOL_S`` wide
around the same crossing, so within ``BAND_XTOL_S``), and the same number of windows.

The plans are drawn at random (one option per job and a size in [0, its request], some jobs
deferred), so the windows are checked against every kind of knob and away from the optimiser.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import numpy as np
import pytest

from advisor import load_case
from advisor.case import AccumulationSchedule, PaddingSchedule, case_from_dict
from advisor.coefficients import Study
from advisor.criterion import BAND_XTOL_S, danger_bands, scan_grid_s, study_scan_grid_s
from advisor.optimizer.instructions import safe_windows
from advisor.optimizer.options import fleet_options, option_coefficients_hz


def reference_windows(case, study, opts, deviation, limit_hz, choice, gpus):
    """The windows as the loop over jobs computed them."""
    scan = study_scan_grid_s(study)
    out = []
    for j, job in enumerate(case.jobs):
        n = float(gpus[j] if gpus[j] > 0 else job.gpus)
        used = deviation[:, choice] @ gpus - deviation[:, choice[j]] * gpus[j]
        budget = limit_hz - used
        sched = job.schedule
        if isinstance(sched, PaddingSchedule):
            t_comp = job.requested_duty * job.requested_period_s

            def duty_of(t, t_comp=t_comp):
                return t_comp / t

            floor_s = t_comp
        elif isinstance(sched, AccumulationSchedule):

            def duty_of(t, ar=sched.allreduce_s):
                return (t - ar) / t

            floor_s = sched.allreduce_s
        else:

            def duty_of(t, d=float(opts.duty[choice[j]])):
                return np.full_like(np.asarray(t, float), d)

            floor_s = 0.0
        lo = max(float(scan[0]), floor_s * 1.02 if floor_s else 0.0)
        hi = float(scan[-1])
        if not lo < hi:
            out.append([])
            continue
        f_peak, z_peak = study.grid.resonances()
        periods = scan_grid_s(lo, hi, z_peak, study.harmonics[None, :] / f_peak[:, None])
        k_idx, o_idx = np.divmod(np.arange(budget.size), len(study.observed))
        reach = study.grid.reaches(k_idx, study.fleet.area_index[j], study.observed[o_idx])
        if not reach.any():
            out.append([[lo, hi]])
            continue

        def excess_at(t, rows=None, j=j, n=n, budget=budget[reach], duty_of=duty_of, reach=reach):
            t = np.asarray(t, float)
            c = option_coefficients_hz(study, np.full(t.size, j), t, duty_of(t))
            return np.max(n * c.reshape(-1, t.size)[reach] - budget[:, None], axis=0)

        excess = excess_at(periods)[:, None]
        (bands,) = danger_bands(periods, excess, excess_at, near_hz=0.02 * limit_hz)
        edges = [lo, *[e for b in bands for e in b], hi]
        out.append([[a, b] for a, b in zip(edges[0::2], edges[1::2], strict=True) if b - a > 1e-9])
    return out


def random_plan(case, seed):
    """Options, deviations and a random plan: one option per job, sizes in [0, request] scaled
    to put the worst row at 98 % of the limit."""
    study = Study.from_case(case)
    opts = fleet_options(case)
    k, o, _, _ = study.shape
    deviation = option_coefficients_hz(study, opts.job, opts.period_s, opts.duty).reshape(k * o, -1)
    rng = np.random.default_rng(seed)
    choice = np.array([rng.choice(opts.of(j)) for j in range(len(case.jobs))])
    gpus = np.array([int(rng.integers(0, job.gpus + 1)) for job in case.jobs])
    gpus[rng.random(gpus.size) < 0.2] = 0  # some deferred: their requested size is scanned
    # scaled so that the worst row is just within the limit, as a plan that binds leaves it
    worst = float(np.max(deviation[:, choice] @ gpus))
    gpus = np.floor(gpus * min(1.0, 0.98 * study.limit_hz / worst)).astype(int)
    return study, opts, deviation, study.limit_hz, choice, gpus


def assert_same_windows(new, old):
    assert len(new) == len(old)
    for got, want in zip(new, old, strict=True):
        assert len(got) == len(want)
        if got:
            np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=BAND_XTOL_S)


def no_reach_case():
    """The fleet case with a fourth area that takes part in no mode, and a job there."""
    case = load_case("fleet")
    data = case.model_dump(mode="json", exclude_none=True)
    data["areas"]["island"] = {"kinetic_energy_gws": 10.0}
    data["sites"]["far"] = {"area": "island", "efficiency": 0.9}
    far = copy.deepcopy(data["jobs"][0])
    far.update(name="far", site="far")
    data["jobs"].append(far)
    return case_from_dict(data)


@pytest.mark.parametrize("name", ["fleet", "three-area", "ieee39"])
@pytest.mark.parametrize("seed", [3, 5])
def test_windows_equal_the_loop_over_jobs(name, seed):
    case = load_case(name)
    study, opts, deviation, limit, choice, gpus = random_plan(case, seed)
    new = safe_windows(case, study, opts, deviation, limit, choice, gpus)
    assert_same_windows(new, reference_windows(case, study, opts, deviation, limit, choice, gpus))
    if name != "ieee39":  # one job at its worst period: no band; else bands cut the scan
        assert any(len(w) > 1 for w in new)


def test_windows_of_a_job_that_reaches_no_row():
    case = no_reach_case()
    study, opts, deviation, limit, choice, gpus = random_plan(case, 2)
    new = safe_windows(case, study, opts, deviation, limit, choice, gpus)
    old = reference_windows(case, study, opts, deviation, limit, choice, gpus)
    assert_same_windows(new, old)
    scan = study_scan_grid_s(study)
    assert new[-1] == [[float(scan[0]), float(scan[-1])]]  # the whole scan: nothing binds it


def test_windows_on_the_benchmark_fleet_equal_the_loop_over_jobs():
    # 100 jobs of the benchmark fleet, 12 options each, at a random plan
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_optimize

    case = case_from_dict(bench_optimize.fleet_data(100, 0, 3.0))
    study, opts, deviation, limit, choice, gpus = random_plan(case, 0)
    new = safe_windows(case, study, opts, deviation, limit, choice, gpus)
    assert_same_windows(new, reference_windows(case, study, opts, deviation, limit, choice, gpus))
    assert sum(len(w) for w in new) > len(new)  # the windows are not all the whole scan


def test_the_jobs_searches_share_their_evaluations(monkeypatch):
    # the vectorisation itself, on 30 benchmark jobs: the loop over jobs evaluates the lines
    # once per job and step of its search; searched together, one call answers every job's step
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import bench_optimize

    from advisor import coefficients
    from advisor.optimizer import instructions, options

    calls = {"new": 0, "loop": 0}

    def counted(key):
        def line_coefficients_hz(*args, **kwargs):
            calls[key] += 1
            return coefficients.line_coefficients_hz(*args, **kwargs)

        return line_coefficients_hz

    case = case_from_dict(bench_optimize.fleet_data(30, 0, 3.0))
    study, opts, deviation, limit, choice, gpus = random_plan(case, 0)
    monkeypatch.setattr(instructions, "line_coefficients_hz", counted("new"))
    new = safe_windows(case, study, opts, deviation, limit, choice, gpus)
    monkeypatch.setattr(options, "line_coefficients_hz", counted("loop"))
    old = reference_windows(case, study, opts, deviation, limit, choice, gpus)
    # the same searches: the same windows, to the bisection's tolerance (a job's bisection
    # runs on while another job's brackets are wider: its edges only get closer)
    assert_same_windows(new, old)
    assert calls["new"] * 3 < calls["loop"]  # measured: 43 against 177
