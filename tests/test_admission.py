"""Admission beside a running fleet (issue 19, item 2): :mod:`advisor.admission`.

References are independent of the decision's own arithmetic: the screen of the whole fleet
(:func:`advisor.screen.screen`, itself tested against the paper's equations) gives the verdict of
every plan, and the best change is found by brute force: every option of the owner's knob at every
candidate site, each at the largest size the screen passes (a bisection on the screen's verdict,
which is monotone in the size since every line's amplitude is).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from advisor.admission import (
    OUTCOMES,
    case_hash,
    decide,
    fixed_job,
    fleet_margins,
    validate_request,
    with_scenario,
)
from advisor.case import load_case
from advisor.errors import CaseError
from advisor.optimizer.options import PADDING_GRID_POINTS, fleet_options
from advisor.optimizer.placement import capacity_use
from advisor.scenarios import Scenarios
from advisor.screen import screen


def _request(case, **job):
    return validate_request(case, job)


def _fleet_safe(case, jobs) -> bool:
    """The screen's verdict on the fleet, and every site within its capacities."""
    fleet = case.model_copy(update={"jobs": list(jobs)})
    return screen(fleet).safe and all(r["within"] for r in capacity_use(fleet))


def _largest_by_screen(case, running, job, top: int) -> int:
    """Largest size in [0, top] the screen passes for ``job`` beside ``running`` (bisection)."""
    if _fleet_safe(case, [*running, fixed_job(job, gpus=top)]):
        return top
    lo, hi = 0, top  # lo passes (0 GPUs: the running fleet itself, checked by the caller)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if _fleet_safe(case, [*running, fixed_job(job, gpus=mid)]):
            lo = mid
        else:
            hi = mid
    return lo


def _brute_best(case, running, request) -> tuple[float, int]:
    """The most throughput (priority × θ × GPUs) of any admissible choice, and its size."""
    one = case.model_copy(update={"jobs": [request]})
    opts = fleet_options(one, PADDING_GRID_POINTS)
    best, size = 0.0, 0
    smallest = max(1, request.smallest_gpus)
    for site in request.candidate_sites:
        for x in range(opts.job.size):
            job = fixed_job(request, site, float(opts.period_s[x]), float(opts.duty[x]))
            n = _largest_by_screen(case, running, job, request.gpus)
            value = request.priority * min(1.0, float(opts.throughput[x])) * n
            if n >= smallest and value > best:
                best, size = value, n
    return best, size


def _running(case, jobs) -> list:
    out = []
    for j in jobs:
        d = decide(case, out, j, windows=False)
        if d.job is not None:
            out.append(d.job)
    return out


# ---- the verdict is the screen's --------------------------------------------------------------
@pytest.mark.parametrize("name", ["fleet", "three-area", "placement", "ieee39"])
def test_fleet_margins_are_the_screens_fleet_rows(name):
    case = load_case(name)
    # the case's jobs, each allowed to shrink (ieee39's one request is over the limit)
    running = _running(case, [j.model_copy(update={"min_gpus": 1}) for j in case.jobs])
    assert running, "some job admitted"
    res = screen(case.model_copy(update={"jobs": running}))
    mine = fleet_margins(case, running)
    assert [(r["mode"], r["area"]) for r in mine] == list(
        zip(res.fleet["mode"], res.fleet["area"], strict=False)
    )
    for col in ("deviation_mhz", "margin_mhz", "limit_mhz", "margin_kept_mhz"):
        np.testing.assert_allclose([r[col] for r in mine], res.fleet[col], rtol=1e-12, atol=1e-12)
    assert [r["verdict"] for r in mine] == list(res.fleet["verdict"])
    # every admitted fleet passes the screen (and the capacities)
    assert _fleet_safe(case, running)


@pytest.mark.parametrize("name", ["fleet", "three-area"])
def test_admit_exactly_when_the_screen_passes_the_request(name):
    """Fixed requests at random sizes beside a running fleet: ``admit`` iff the screen of the
    fleet with the request passes; otherwise (min_gpus = gpus, one site) ``defer``."""
    case = load_case(name)
    running = _running(case, case.jobs[:2])
    rng = np.random.default_rng(7)
    outcomes = set()
    for _ in range(12):
        site = str(rng.choice(list(case.sites)))
        req = _request(
            case, name="new", site=site, gpu_model="H100", gpus=int(rng.integers(1000, 80000)),
            iteration_period_s=float(rng.uniform(1.0, 8.0)), duty=float(rng.uniform(0.3, 0.9)),
        )  # fmt: skip
        d = decide(case, running, req, windows=False)
        safe = _fleet_safe(case, [*running, fixed_job(req)])
        assert d.outcome == ("admit" if safe else "defer")
        outcomes.add(d.outcome)
        assert d.outcome in OUTCOMES
        if d.outcome == "admit":
            assert d.job.gpus == req.gpus
            assert d.instruction is None
            assert d.job.iteration_period_s == req.iteration_period_s
    assert outcomes == {"admit", "defer"}, "the draw covers both answers"


def test_the_largest_fitting_size_is_exact():
    """A fixed request that may shrink: the size admitted is the screen's largest (brute force by
    bisection), not one GPU less."""
    case = load_case("fleet")
    running = _running(case, case.jobs[:3])
    for period, duty in [(2.0, 0.8), (4.0, 0.6), (3.9, 0.81)]:
        req = _request(
            case, name="new", site="dakota", gpus=900000, min_gpus=1,
            iteration_period_s=period, duty=duty,
        )  # fmt: skip
        d = decide(case, running, req, windows=False)
        n = _largest_by_screen(case, running, req, req.gpus)
        assert 0 < n < req.gpus, "the draw must bind"
        assert d.outcome == "admit_changed"
        assert d.job.gpus == n
        assert d.instruction == f"run {n:,} GPUs of 900,000"


@pytest.mark.parametrize("name", ["fleet", "placement"])
def test_the_change_is_the_best_by_brute_force(name):
    """Each of the case's own requests (knobs, candidate sites, min_gpus) beside the others
    admitted before it: the decision's throughput equals the best of every choice the screen
    passes (brute force), and its plan passes the screen."""
    case = load_case(name)
    running: list = []
    changed = 0
    for req in case.jobs:
        d = decide(case, running, req, windows=False)
        best, _ = _brute_best(case, running, req)
        if d.outcome == "defer":
            assert best == 0.0
            continue
        one = case.model_copy(update={"jobs": [req]})
        opts = fleet_options(one, PADDING_GRID_POINTS)
        theta = {
            (round(float(t), 9), round(float(u), 9)): min(1.0, float(v))
            for t, u, v in zip(opts.period_s, opts.duty, opts.throughput, strict=True)
        }
        value = (
            req.priority
            * theta[(round(d.job.iteration_period_s, 9), round(d.job.duty, 9))]
            * d.job.gpus
        )
        assert value == pytest.approx(best, rel=1e-12)
        assert d.job.site in req.candidate_sites
        assert d.job.gpus >= max(1, req.smallest_gpus)
        assert _fleet_safe(case, [*running, d.job])
        changed += d.outcome == "admit_changed"
        running.append(d.job)
    assert changed >= 2, "the case's requests exercise the change"


def test_line_rule_size_is_exact_by_brute_force():
    """Under the ``line`` rule the fleet is not a sum of rows per job: the size comes from
    :func:`advisor.criterion.fleet_rows_hz`; it equals the screen's bisection."""
    case = load_case("three-area").model_copy(update={"rule": "line"})
    running = _running(case, case.jobs[:3])
    for period in (2.0, 2.6, 4.0):
        req = _request(
            case, name="new", site="dakota", gpus=2000000, min_gpus=1,
            iteration_period_s=period, duty=0.7,
        )  # fmt: skip
        d = decide(case, running, req, windows=False)
        n = _largest_by_screen(case, running, req, req.gpus)
        assert d.job is not None
        assert d.job.gpus == n


def test_defer_names_the_binding_row_the_change_and_safe_windows():
    case = load_case("ieee39")
    req = case.jobs[0]  # 100 000 GPUs at 1.667 s: over the limit (the paper's case study)
    d = decide(case, [], req)
    assert d.outcome == "defer"
    assert d.job is None
    res = screen(case)
    worst = res.fleet.loc[res.fleet["margin_mhz"].idxmin()]
    assert d.binding["mode"] == worst["mode"]
    assert d.binding["area"] == worst["area"]
    assert d.binding["margin_mhz"] == pytest.approx(worst["margin_mhz"], rel=1e-12)
    # the change: the largest size the screen passes at the requested schedule
    n = _largest_by_screen(case, [], req, req.gpus)
    assert d.change["gpus"] == n
    assert d.change["iteration_period_s"] == req.iteration_period_s
    # the safe windows: inside each, the request fits; the requested period is in none
    assert d.safe_windows_s
    t = req.requested_period_s
    assert not any(lo <= t <= hi for lo, hi in d.safe_windows_s)
    for lo, hi in d.safe_windows_s:
        for p in (lo + 1e-3 * (hi - lo), 0.5 * (lo + hi), hi - 1e-3 * (hi - lo)):
            assert _fleet_safe(case, [fixed_job(req, iteration_period_s=p)])
    # between two windows, the request does not fit
    for (_, a), (b, _) in zip(d.safe_windows_s, d.safe_windows_s[1:], strict=False):
        assert not _fleet_safe(case, [fixed_job(req, iteration_period_s=0.5 * (a + b))])


def test_capacity_binds_the_size():
    case = load_case("placement")
    spec = case.sites["texas"]
    assert spec.capacity_gpus == 100000
    assert spec.capacity_mw is None
    req = _request(
        case, name="new", site="texas", gpus=150000, min_gpus=1, iteration_period_s=7.0, duty=0.5,
        gpu_model="A100",
    )  # fmt: skip
    d = decide(case, [], req, windows=False)
    if d.job.gpus == 100000:
        assert d.instruction == "run 100,000 GPUs of 150,000"
    assert d.job.gpus <= 100000
    assert d.job.gpus == _largest_by_screen(case, [], req, req.gpus)


def test_a_running_fleet_over_the_limit_defers_everything_and_says_so():
    """The grid's hour changed (less inertia): the running fleet is over; nothing is admitted,
    even a job that reaches no mode's area less."""
    case = load_case("fleet")
    running = _running(case, case.jobs)
    weak = with_scenario(case, {f"{a}.kinetic_energy_gws": 0.2 * s.kinetic_energy_gws
                                for a, s in case.areas.items()})  # fmt: skip
    assert not screen(weak.model_copy(update={"jobs": running})).safe
    req = _request(weak, name="small", site="ohio", gpus=10, iteration_period_s=3.0, duty=0.5)
    d = decide(weak, running, req, windows=False)
    assert d.outcome == "defer"
    assert d.reason.startswith("the running fleet alone is over the planning limit")


def test_planning_margin_is_kept():
    """With a margin share the rows' limit is the planning limit: the size falls in proportion
    under the envelope rule with no running fleet (deviation linear in the size)."""
    base = load_case("fleet")
    kept = base.model_copy(update={"planning_margin_share": 0.25})
    req = _request(base, name="new", site="dakota", gpus=200000, min_gpus=1,
                   iteration_period_s=4.0, duty=0.8)  # fmt: skip
    n0 = decide(base, [], req, windows=False).job.gpus
    n1 = decide(kept, [], req, windows=False).job.gpus
    assert n1 == _largest_by_screen(kept, [], req, req.gpus)
    assert n1 == pytest.approx(0.75 * n0, abs=1.0)


def test_with_scenario_is_the_sweeps_case_at():
    case = load_case("fleet")
    sc = Scenarios.of_case(case, hours=[0])
    cols = sc.to_frame().drop(columns=["hour"]).iloc[0].to_dict()
    cols = {k: v * (1.1 if k.endswith("frequency_hz") else 0.9) for k, v in cols.items()}
    mine = with_scenario(case, cols)
    for m in mine.modes:
        assert m.frequency_hz == pytest.approx(cols[f"{m.name}.frequency_hz"])
        assert m.damping_ratio == pytest.approx(cols[f"{m.name}.damping_ratio"])
    for a, s in mine.areas.items():
        assert s.kinetic_energy_gws == pytest.approx(cols[f"{a}.kinetic_energy_gws"])
    assert case_hash(mine) != case_hash(case)
    assert with_scenario(case, {}) is case


@pytest.mark.parametrize(
    ("values", "field"),
    [
        ({"nowhere.frequency_hz": 0.3}, "values.nowhere.frequency_hz"),
        ({"coastal.damping_ratio": 1.5}, "values.coastal.damping_ratio"),
        ({"north.kinetic_energy_gws": -1}, "values.north.kinetic_energy_gws"),
        ({"north.frequency_hz": "fast"}, "values.north.frequency_hz"),
    ],
)
def test_with_scenario_refuses_bad_columns(values, field):
    with pytest.raises(CaseError) as err:
        with_scenario(load_case("fleet"), values)
    assert err.value.problems[0].field == field


@pytest.mark.parametrize(
    ("job", "field"),
    [
        ({"name": "x", "site": "mars", "gpus": 9, "iteration_period_s": 2, "duty": 0.5},
         "job.site"),
        ({"name": "x", "site": "ohio", "gpus": 9, "iteration_period_s": 2, "duty": 1.5},
         "job.duty"),
        ({"name": "x", "site": "ohio", "gpus": 0, "iteration_period_s": 2, "duty": 0.5},
         "job.gpus"),
        ({"name": "x", "site": "ohio", "gpus": 10, "duty": 0.5}, "job.iteration_period_s"),
        ({"name": "x", "site": "ohio", "gpus": 10, "iteration_period_s": 2, "duty": 0.5,
          "gpu_model": "Z9"}, "job.gpu_model"),
    ],
)  # fmt: skip
def test_validate_request_names_the_field(job, field):
    with pytest.raises(CaseError) as err:
        validate_request(load_case("fleet"), job, source="POST /v1/admissions")
    assert err.value.source == "POST /v1/admissions"
    assert field in [p.field for p in err.value.problems]


def test_decision_json_is_plain_and_complete():
    case = load_case("fleet")
    d = decide(case, [], case.jobs[0])
    out = d.to_json()
    assert set(out) == {"outcome", "job", "instruction", "reason", "margins", "binding",
                        "safe_windows_s", "change", "case_hash"}  # fmt: skip
    assert out["case_hash"] == case_hash(case)
    assert len(out["case_hash"]) == 64
    import json

    json.dumps(out, allow_nan=False)
    if out["job"] is not None:
        # the admitted job is a case-file job, fixed: it validates and carries no knob
        again = validate_request(case, out["job"])
        assert again.schedule is None
        assert again.min_gpus == again.gpus
        assert math.isclose(again.iteration_period_s, d.job.iteration_period_s)


def test_settle_lowers_a_size_over_the_limit_to_the_screens_largest():
    """The guard behind the floored sizes: a size a few GPUs over is lowered to the screen's
    largest; one far over is refused (None), never admitted over the limit."""
    from advisor.admission import _settle

    case = load_case("fleet")
    running = _running(case, case.jobs[:3])
    req = _request(case, name="new", site="dakota", gpus=900000, iteration_period_s=2.0, duty=0.8)
    n = _largest_by_screen(case, running, req, req.gpus)
    assert 0 < n < req.gpus
    got = _settle(case, running, fixed_job(req, gpus=n + 3))
    assert got is not None
    assert got[0].gpus == n
    assert _settle(case, running, fixed_job(req, gpus=n + 1000)) is None


@pytest.mark.parametrize("seed", range(6))
def test_line_terms_are_the_line_rules_rows(seed):
    """:func:`advisor.criterion.line_terms` (sorted pairs) against :func:`fleet_rows_hz` (the
    dense (L, J, N) form the screen's tests check against the closed form): every anchor's sum,
    with and without one job's terms, and the largest, :func:`fleet_deviation_hz`."""
    from advisor.criterion import fleet_deviation_hz, fleet_rows_hz, line_terms

    rng = np.random.default_rng(seed)
    k, o, j, n = 2, 3, 7, 5
    # periods from a short list, so that lines coincide exactly, and a few near each other
    periods = rng.choice([1.5, 2.0, 3.0, 3.0 * (1 + 2e-3), 4.5], size=j)
    f = np.arange(1, n + 1)[None, :] / periods[:, None]
    c = rng.uniform(0, 1e-6, size=(k, o, j, n))
    c[:, :, 0, 2] = 0.0  # a vanished harmonic
    sizes = rng.integers(1, 1000, size=j).astype(float)
    window = np.array([0.004, 0.4])  # per mode [Hz]; the wide one holds several lines of a job
    rows, row_of = fleet_rows_hz(f, c, sizes, "line", coincidence_hz=window)
    dense = rows.reshape(k, o, j * n, j)  # rows run mode, area, anchor
    assert np.array_equal(row_of.reshape(k, o, j * n)[:, :, 0], np.arange(k * o).reshape(k, o))
    terms = line_terms(f, c * sizes[:, None], coincidence_hz=window)
    for m, t in enumerate(terms):
        np.testing.assert_allclose(t.sums(), dense[m].sum(axis=-1), rtol=1e-12, atol=0)
        for out in (0, 3):
            without = dense[m].sum(axis=-1) - np.where(
                np.repeat(np.arange(j), n) == out, 0.0, dense[m][:, :, out]
            )
            np.testing.assert_allclose(t.sums(leave_out=out), without, rtol=1e-12, atol=1e-30)
    fleet = fleet_deviation_hz(f, c, sizes, "line", coincidence_hz=window)
    mine = np.stack([t.sums().max(axis=1) for t in terms])
    np.testing.assert_allclose(mine, fleet, rtol=1e-12)
    assert any(t.anchor.size for t in terms), "the draw has coinciding lines"
