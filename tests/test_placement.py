"""Placement (issue 17): the optimiser chooses where each job runs, within the sites' capacities.

Reference (independent of :mod:`advisor.optimizer.placement` and of the programme): every
combination of one (site, schedule option) per job is enumerated; for each, the case is written
again with every job requested at that site and schedule (a schema-v1 job, so the coefficients
come from the plain screening core, no placement code), and the best whole sizes are found by
scipy's ``milp`` (integer sizes) under the deviation rows and the capacity rows written out
here from the case's fields:

    sum_{j at s} N_j <= capacity_gpus_s,
    sum_{j at s} N_j * tdp_j / efficiency_s <= 1e6 * (capacity_mw_s - base_load_mw_s).

The best of them is the optimum; a plan is correct when its value lies between the optimum of
the rows held 1e-6 of the limit inside it (the optimiser keeps every row 1e-9 inside,
``discrete.ROW_MARGIN``) and the optimum on the limit itself.
"""

from __future__ import annotations

import copy
import itertools
import math

import numpy as np
import pytest
import yaml
from scipy.optimize import Bounds, LinearConstraint, milp
from typer.testing import CliRunner

from advisor import optimize
from advisor.case import case_from_dict, load_case, packaged_cases
from advisor.cli import app
from advisor.coefficients import Study
from advisor.optimizer.options import fleet_options, option_coefficients_hz
from tests.test_optimize import grid_data

runner = CliRunner()


def placement_data(limit_mhz: float = 20.0) -> dict:
    """Three sites in three areas; ``sa`` holds 50 000 GPUs, ``sb`` 30 MW with 4 MW of its own."""
    data = grid_data(limit=limit_mhz)
    data["schema_version"] = 2
    data["sites"]["sa"]["capacity_gpus"] = 50_000
    data["sites"]["sb"].update(capacity_mw=30.0, base_load_mw=4.0)
    return data


def _job(name, site, sites, gpus, period, duty, min_gpus=0, options=()):
    job = {
        "name": name,
        "site": site,
        "sites": list(sites),
        "gpus": gpus,
        "iteration_period_s": period,
        "duty": duty,
        "min_gpus": min_gpus,
    }
    if options:
        job["schedule"] = {"kind": "options", "options": list(options)}
    return job


def _as_v1(data: dict, sites: list[str], schedules: list[dict]) -> dict:
    """The case with every job requested at a site and schedule, no candidates (module doc)."""
    out = copy.deepcopy(data)
    for job, site, sched in zip(out["jobs"], sites, schedules, strict=True):
        job.update(site=site, sites=None, schedule=None, **sched)
    return out


def enumerate_placements(data: dict, inside: float = 0.0):
    """Best value, and per combination ``(value, moves, sites, options)`` (each job's site and
    place in its schedule table, the request 0), of every (site, option) per job."""
    case = case_from_dict(data)
    opts = fleet_options(case)
    per_job = []
    for j, job in enumerate(case.jobs):
        scheds = [
            {"iteration_period_s": float(opts.period_s[x]), "duty": float(opts.duty[x]),
             "theta": float(opts.throughput[x])}
            for x in opts.of(j)
        ]  # fmt: skip
        per_job.append([(s, k, sc) for s in job.candidate_sites for k, sc in enumerate(scheds)])
    limit = case.max_deviation_mhz * 1e-3
    best, table = None, []
    for combo in itertools.product(*per_job):
        sites = [c[0] for c in combo]
        scheds = [{k: v for k, v in c[2].items() if k != "theta"} for c in combo]
        placed = case_from_dict(_as_v1(data, sites, scheds))
        study = Study.from_case(placed)
        k, o, _, _ = study.shape
        jobs = np.arange(len(placed.jobs))
        periods = np.array([s["iteration_period_s"] for s in scheds])
        duties = np.array([s["duty"] for s in scheds])
        dev = option_coefficients_hz(study, jobs, periods, duties).reshape(k * o, -1) / limit
        rows, ub = [dev], [np.full(k * o, 1.0 - inside)]
        for name, spec in case.sites.items():
            at = np.array([s == name for s in sites], float)
            if spec.capacity_gpus is not None:
                rows.append(at[None, :])
                ub.append([spec.capacity_gpus])
            if spec.capacity_mw is not None:
                tdp = np.array([case.gpu(jb.gpu_model).tdp_w for jb in case.jobs])
                rows.append((at * tdp / spec.efficiency)[None, :])
                ub.append([1e6 * (spec.capacity_mw - (spec.base_load_mw or 0.0))])
        value = np.array(
            [jb.priority * min(1.0, c[2]["theta"]) for jb, c in zip(case.jobs, combo, strict=True)]
        )
        res = milp(
            -value,
            constraints=LinearConstraint(np.vstack(rows), -np.inf, np.concatenate(ub)),
            integrality=np.ones(len(jobs)),
            bounds=Bounds([jb.smallest_gpus for jb in case.jobs], [jb.gpus for jb in case.jobs]),
        )
        if res.status != 0:
            continue
        moves = sum(s != jb.site for s, jb in zip(sites, case.jobs, strict=True))
        table.append((-res.fun, moves, sites, [c[1] for c in combo]))
        best = -res.fun if best is None else max(best, -res.fun)
    return best, table


def _capacity_ok(case, plan) -> bool:
    for name, spec in case.sites.items():
        at = plan[plan["site"] == name]
        gpus = int(at["n_gpu"].sum())
        tdp = np.array([case.gpu(case.jobs[i].gpu_model).tdp_w for i in at.index])
        mw = float((at["n_gpu"].to_numpy() * tdp).sum()) / spec.efficiency / 1e6
        if spec.capacity_gpus is not None and gpus > spec.capacity_gpus:
            return False
        if spec.capacity_mw is not None and mw + (spec.base_load_mw or 0.0) > spec.capacity_mw:
            return False
    return True


def _plan_screens_safe(data: dict, plan) -> bool:
    """The plan written as a v1 case (each job at its planned site, schedule and size),
    screened by the plain screen."""
    from advisor import screen

    out = copy.deepcopy(data)
    jobs = []
    for job, row in zip(out["jobs"], plan.itertuples(index=False), strict=True):
        if row.n_gpu == 0:
            continue
        job.update(site=row.site, sites=None, schedule=None, gpus=int(row.n_gpu),
                   iteration_period_s=float(row.iteration_period_s), duty=float(row.duty),
                   min_gpus=None)  # fmt: skip
        jobs.append(job)
    out["jobs"] = jobs
    return screen(case_from_dict(out)).safe


def _random_fleet(seed: int) -> dict:
    """Two or three jobs, each with two or three candidate sites and up to two options, on the
    capacities of :func:`placement_data`, a limit drawn so that the request rarely fits."""
    rng = np.random.default_rng(seed)
    data = placement_data(float(rng.uniform(8.0, 30.0)))
    for i in range(int(rng.integers(2, 4))):
        sites = list(rng.permutation(["sa", "sb", "sc"])[: int(rng.integers(2, 4))])
        options = [
            {"iteration_period_s": float(rng.uniform(1.2, 8.0)),
             "duty": float(rng.uniform(0.3, 0.9)), "throughput": float(rng.uniform(0.7, 1.0))}
            for _ in range(int(rng.integers(0, 3)))
        ]  # fmt: skip
        gpus = int(rng.integers(5_000, 60_000))
        data["jobs"].append(
            _job(f"j{i}", sites[0], sites, gpus, float(rng.uniform(1.2, 8.0)),
                 float(rng.uniform(0.3, 0.9)), int(rng.choice([0, gpus // 2])), options)
        )  # fmt: skip
    return data


@pytest.mark.parametrize("seed", range(8))
def test_placement_matches_an_enumeration(seed):
    """The plan's value is the enumerated optimum over sites, schedules and whole sizes (module
    doc), its bound is valid, it keeps every capacity, passes the plain screen at its sites, and
    moves no more jobs than the fewest moves of any plan of its value."""
    data = _random_fleet(seed)
    best, table = enumerate_placements(data)
    inside, _ = enumerate_placements(data, inside=1e-6)
    case = case_from_dict(data)
    result = optimize(case, remedies=False)
    if best is None:
        assert result.status == "infeasible"
        return
    assert result.status == "optimal"
    assert (inside or 0.0) * (1 - 1e-7) - 1e-6 <= result.objective <= best * (1 + 1e-9) + 1e-6
    assert result.upper_bound >= result.objective
    plan = result.plan
    assert list(plan["requested_site"]) == [j.site for j in case.jobs]
    assert all(s in j.candidate_sites for s, j in zip(plan["site"], case.jobs, strict=True))
    assert _capacity_ok(case, plan)
    assert _plan_screens_safe(data, plan)
    moved = int((plan["site"] != plan["requested_site"]).sum())
    fewest = min(m for v, m, _, _ in table if v >= result.objective * (1 - 1e-9) - 1e-6)
    assert moved == fewest
    assert all(plan.loc[plan["site"] != plan["requested_site"], "changed"])


def moving_atlas_data() -> dict:
    """Job atlas at sc on m2's resonance (T = 1/0.6 s), free to move to sa (capacity 100 000
    GPUs), with a slower schedule worth θ 0.8 and costs (a move 0.5 per GPU-day)."""
    data = placement_data(limit_mhz=20.0)
    data["sites"]["sa"]["capacity_gpus"] = 100_000
    data["costs"] = {"lost_throughput_per_gpu_hour": 2.0, "move_per_gpu_day": 0.5}
    data["jobs"] = [
        _job("atlas", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5, 0,
             [{"iteration_period_s": 4.7, "duty": 0.5, "throughput": 0.8}]),
    ]  # fmt: skip
    return data


def test_a_resonant_job_moves_to_the_area_outside_the_mode():
    """Job atlas at sc sits on m2's resonance (T = 1/0.6 s; sc's area c is in m2 and not in m1);
    area a takes part only in m1 (0.3 Hz), far below atlas's lines, so moving it to sa keeps its
    full size and schedule, worth more than any reschedule (θ 0.8). Moving is its one change:
    the instruction says where, and prices the GPUs away at costs.move_per_gpu_day."""
    data = moving_atlas_data()
    stay = copy.deepcopy(data)
    stay["jobs"][0]["sites"] = ["sc"]
    pinned = optimize(case_from_dict(stay), remedies=False)
    result = optimize(case_from_dict(data), remedies=False)
    row = result.plan.iloc[0]
    assert result.status == "optimal"
    if row.site != "sa" or row.n_gpu != 40_000:
        pytest.fail(f"expected atlas moved whole to sa, got {row.to_dict()}")
    assert result.objective > pinned.objective  # pinned, it must lose throughput
    rec = result.instructions[result.instructions["recommended"]].iloc[0]
    assert rec.action == "move"
    assert rec.detail.startswith("run atlas at sa (requested at sc): 40,000 GPUs at T_iter 1.667")
    assert rec.cost_per_day == pytest.approx(0.5 * 40_000)


def test_a_full_site_takes_no_more_than_its_capacity():
    """Both jobs gain by moving to sa (outside m2), where 80 000 GPUs would fit the modes, but
    sa holds 50 000: the plan fills it to exactly that (a capacity is a whole number of GPUs,
    not one less for the programme's margins), and at sc, on m2's resonance, fewer than 10 000
    fit, so both jobs go to sa."""
    data = placement_data(limit_mhz=20.0)
    data["jobs"] = [
        _job("a1", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5),
        _job("a2", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5),
    ]
    result = optimize(case_from_dict(data), remedies=False)
    plan = result.plan
    assert int(plan.loc[plan["site"] == "sa", "n_gpu"].sum()) == 50_000
    best, _ = enumerate_placements(data)
    assert result.objective == pytest.approx(best, rel=1e-7)


def test_capacity_alone_makes_a_fleet_infeasible_and_the_diagnosis_names_it():
    """Two jobs that must run whole (min_gpus = gpus) at sb, whose 26 MW of room (30 MW less 4
    of base load) holds 26e6 * 0.9 / 700 = 33 428 H100s: 40 000 GPUs cannot fit anywhere, and
    the diagnosis names sb's capacity_mw."""
    data = placement_data(limit_mhz=500.0)  # no mode binds
    data["jobs"] = [
        _job("b1", "sb", ["sb"], 20_000, 3.0, 0.5, 20_000),
        _job("b2", "sb", ["sb"], 20_000, 5.0, 0.5, 20_000),
    ]
    result = optimize(case_from_dict(data), remedies=False)
    assert result.status == "infeasible"
    caps = [b for b in result.diagnosis["binding"] if "capacity" in b]
    assert caps
    assert caps[0]["site"] == "sb"
    assert caps[0]["capacity"] == "capacity_mw"
    # 40 000 H100s at 700 W through 0.9, plus 4 MW of base load
    assert caps[0]["needed"] == pytest.approx(40_000 * 700 / 0.9 / 1e6 + 4.0, rel=1e-6)
    assert "site sb" in result.diagnosis["message"]


def test_a_version_1_case_loads_unchanged_and_plans_as_before():
    """Every packaged case but the placement example is schema v1 (no placement field): it
    loads with version 1 and its plan has each job at its own site."""
    names = set(packaged_cases())
    assert "placement" in names
    assert load_case("placement").schema_version == 2
    for name in names - {"placement"}:
        case = load_case(name)
        assert case.schema_version == 1
        assert all(j.candidate_sites == [j.site] for j in case.jobs)
    result = optimize("fleet", remedies=False)
    assert list(result.plan["site"]) == list(result.plan["requested_site"])


BAD = [
    # (change to the v2 data, field path, words in the message)
    (lambda d: d.pop("schema_version"), "sites.sa.capacity_gpus", "schema_version: 2"),
    (lambda d: d["jobs"][0]["sites"].append("nowhere"), "jobs[0].sites[2]", "no such site"),
    (lambda d: d["jobs"][0]["sites"].append("sa"), "jobs[0].sites[2]", "listed twice"),
    (lambda d: d["jobs"][0].update(sites=["sa"]), "jobs[0].sites", "own site 'sc'"),
    (lambda d: d["sites"]["sa"].update(capacity_gpus=0), "sites.sa.capacity_gpus", "greater"),
    (lambda d: d["sites"]["sb"].update(capacity_mw=-5.0), "sites.sb.capacity_mw", "greater"),
    (lambda d: d["sites"]["sb"].update(base_load_mw=31.0), "sites.sb.base_load_mw", "exceeds"),
]


@pytest.mark.parametrize(("change", "field", "words"), BAD)
def test_bad_placement_fields_are_refused_with_their_path(tmp_path, change, field, words):
    """Exit 2, the file, the field path and the value; no traceback, no plan printed."""
    data = placement_data()
    data["jobs"] = [_job("atlas", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5)]
    change(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    res = runner.invoke(app, ["optimize", str(path), "--format", "json"])
    assert res.exit_code == 2, res.output
    assert f"{path}: {field}:" in res.output
    assert words in res.output
    assert "Traceback" not in res.output
    assert '"plan"' not in res.output


def test_moving_every_job_is_not_chosen_when_one_move_does():
    """Two identical resonant jobs at sc, one limit that holds one of them whole: moving either to
    sa (capacity 100 000) gives the optimum, moving both gives the same value; the tie-break
    moves exactly one (fewest moves first)."""
    data = placement_data(limit_mhz=20.0)
    data["sites"]["sa"]["capacity_gpus"] = 100_000
    one = _job("a1", "sc", ["sc", "sa"], 10_000, 1 / 0.6, 0.5)
    data["jobs"] = [one, dict(one, name="a2")]
    # the limit: one job alone at sc exactly fits (its deviation, from the plain screen)
    from advisor import screen

    alone = copy.deepcopy(data)
    alone["jobs"] = [dict(one, sites=None)]
    dev = float(screen(case_from_dict(alone)).jobs["deviation_mhz"].max())
    data["max_deviation_mhz"] = dev * 1.5  # one fits whole, two do not
    result = optimize(case_from_dict(data), remedies=False)
    assert result.objective == pytest.approx(20_000)
    assert (result.plan["site"] == "sa").sum() == 1
    assert math.isclose(result.upper_bound, result.objective, rel_tol=1e-7)


def test_a_schedule_change_is_preferred_to_a_move_of_equal_value():
    """Atlas on m2's resonance at sc may move to sa (outside m2) or switch at sc to a schedule
    of the same throughput (θ = 1) off resonance: both keep it whole, of equal value. Fewest
    moves comes first, so it stays at sc and reschedules (a move weighed no more than a schedule
    change would pick the move: its schedule is the request's)."""
    data = placement_data(limit_mhz=20.0)
    data["sites"]["sa"]["capacity_gpus"] = 100_000
    data["jobs"] = [
        _job("atlas", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5, 0,
             [{"iteration_period_s": 7.9, "duty": 0.5, "throughput": 1.0}]),
    ]  # fmt: skip
    result = optimize(case_from_dict(data), remedies=False)
    row = result.plan.iloc[0]
    assert result.objective == pytest.approx(40_000)
    assert row.site == "sc"
    assert row.iteration_period_s == pytest.approx(7.9)


def test_safe_windows_at_every_candidate_site_are_what_the_screen_finds_there():
    """Per job and candidate site, the windows of T_iter beside the rest of the plan: at the
    middle of every window the plain screen of the plan with the job moved there (at its planned
    size and duty) is safe, at the middle of every gap between windows it is not; a site the
    job's planned size would overfill has no window."""
    data = placement_data(limit_mhz=20.0)
    data["jobs"] = [
        _job("atlas", "sc", ["sc", "sa", "sb"], 60_000, 1 / 0.6, 0.5, 0,
             [{"iteration_period_s": 3.1, "duty": 0.7, "throughput": 0.9}]),
        _job("bolt", "sa", ["sa", "sb"], 30_000, 3.33, 0.6, 10_000),
    ]  # fmt: skip
    result = optimize(case_from_dict(data), remedies=False)
    plan = result.plan
    checked = 0
    for j, name in enumerate(plan["job"]):
        by_site = result.site_windows[name]
        assert set(by_site) == set(data["jobs"][j]["sites"])
        assert by_site[plan.iloc[j].site] == result.windows[name]
        for site, windows in by_site.items():
            row = plan.iloc[j]
            if not windows:  # the size would overfill the site
                spec = data["sites"][site]
                here = plan[(plan["site"] == site) & (plan["job"] != name)]["n_gpu"].sum()
                gpus = here + row.n_gpu
                mw = gpus * 700 / spec["efficiency"] / 1e6 + spec.get("base_load_mw", 0.0)
                assert gpus > spec.get("capacity_gpus", math.inf) or mw > spec.get(
                    "capacity_mw", math.inf
                )
                continue
            edges = [t for w in windows for t in w]
            inside = [(a + b) / 2 for a, b in windows]
            gaps = [(b + a) / 2 for b, a in zip(edges[1:-1:2], edges[2::2], strict=True)]
            for t, safe in [(t, True) for t in inside] + [(t, False) for t in gaps]:
                moved = plan.copy()
                moved.loc[j, "site"] = site
                moved.loc[j, "iteration_period_s"] = t
                assert _plan_screens_safe(data, moved) == safe, (name, site, t)
                checked += 1
    assert checked >= 10


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_the_cost_of_forcing_each_choice_brackets_the_enumeration(seed):
    """``negotiate``: per job and forced choice (its request, a site, a schedule), the true
    forced optimum (the enumeration restricted to that choice) lies within the row's
    [value, bound]; where the row is proven optimal it is the forced optimum; where no
    combination fits, the row says infeasible."""
    data = _random_fleet(seed)
    best, table = enumerate_placements(data)
    assert best is not None  # seeds whose fleets have a plan to negotiate over
    case = case_from_dict(data)
    result = optimize(case, remedies=False, negotiate=True)
    neg = result.negotiation
    assert neg["node_limit"] > 0
    assert neg["rows"]
    names = [j.name for j in case.jobs]
    for row in neg["rows"]:
        j = names.index(row["job"])
        keep = [
            v
            for v, _, sites, options in table
            if (row["site"] is None or sites[j] == row["site"])
            and (row["option"] is None or options[j] == row["option"])
        ]
        if not keep:
            assert row["status"] == "infeasible", row
            continue
        truth = max(keep)
        assert row["value"] <= truth * (1 + 1e-9) + 1e-6
        assert row["bound"] >= truth * (1 - 1e-7) - 1e-6
        if row["status"] == "optimal":
            assert row["value"] == pytest.approx(truth, rel=1e-6)
        # the cost of forcing: never more than the plan's value less the forced optimum
        assert row["cost_low"] <= result.objective - truth + 1e-6 * result.objective


def test_a_padding_job_with_candidate_sites_keeps_a_valid_bound_and_its_refinement():
    """A padding job (t_comp fixed, T free in [T_req, 2 T_req]) at sc on m2's resonance, which
    may also run at sb (inside m1 and m2 at other weights), beside a fixed job at sb. The bound
    (the relaxation over padding cells at both sites, then HiGHS's) must hold against a brute
    force over a dense grid of periods at each site (whole sizes by milp, the plain screen's
    coefficients), the plan must keep the capacities and pass the plain screen."""
    data = placement_data(limit_mhz=12.0)
    # (with sb's capacity_mw the programme of 400 padding periods at two sites takes HiGHS
    # about a minute at its root: docs/architecture.md, placement; left out here)
    del data["sites"]["sb"]["capacity_mw"], data["sites"]["sb"]["base_load_mw"]
    t0 = 1 / 0.6
    pad = _job("pad", "sc", ["sc", "sb"], 30_000, t0, 0.5)
    pad.pop("duty")
    pad.update(duty=0.5, schedule={"kind": "padding", "max_iteration_period_s": 2 * t0})
    data["jobs"] = [pad, _job("fix", "sb", ["sb"], 20_000, 4.0, 0.6)]
    case = case_from_dict(data)
    result = optimize(case, remedies=False)
    assert result.status in ("optimal", "feasible")
    assert _capacity_ok(case, result.plan)
    assert _plan_screens_safe(data, result.plan)
    # brute force: periods on a dense grid (finer than the optimiser's), each site, milp sizes
    dense = copy.deepcopy(data)
    periods = np.geomspace(t0, 2 * t0, 41)
    dense["jobs"][0]["schedule"] = {
        "kind": "options",
        "options": [
            {
                "iteration_period_s": float(t),
                "duty": float(0.5 * t0 / t),
                "throughput": float(t0 / t),
            }
            for t in periods[1:]
        ],
    }
    best, _ = enumerate_placements(dense)
    assert result.upper_bound >= best * (1 - 1e-9)
    assert result.objective <= result.upper_bound * (1 + 1e-9)
    assert result.objective >= best * (1 - 1e-3)  # the grid and its refinement, near the best


def test_a_sweep_plans_the_placement_hour_by_hour():
    """``sweep_optimize`` on a placement case: each hour's plan (sites included) is the
    optimiser's on the case carrying that hour's modes (Scenarios.case_at)."""
    from advisor.scenarios import monte_carlo
    from advisor.sweep import sweep_optimize

    data = placement_data(limit_mhz=20.0)
    data["jobs"] = [
        _job("atlas", "sc", ["sc", "sa"], 40_000, 1 / 0.6, 0.5, 0,
             [{"iteration_period_s": 4.7, "duty": 0.5, "throughput": 0.8}]),
        _job("bolt", "sa", ["sa", "sb"], 20_000, 3.2, 0.6),
    ]  # fmt: skip
    case = case_from_dict(data)
    sc = monte_carlo(case, 3, seed=4, damping_sigma=0.3, frequency_sigma=0.05)
    got = sweep_optimize(case, sc)
    for s in range(3):
        ref = optimize(sc.case_at(case, s), remedies=False)
        row = got.hours.iloc[s]
        assert row["objective"] == pytest.approx(ref.objective, rel=1e-12)
        plan = got.jobs[got.jobs["hour"] == sc.hours[s]].reset_index(drop=True)
        assert list(plan["site"]) == list(ref.plan["site"])


def test_the_report_negotiates_when_asked(tmp_path):
    """``advisor report --plan --negotiate``: the section lists every row of the optimiser's
    negotiation table with its bracket; without --negotiate there is no such section, and
    --negotiate without --plan is refused (exit 2)."""
    import html as html_lib
    import json as json_lib

    from advisor.report import report

    out = report("placement", tmp_path / "neg", plan=True, negotiate=True)
    page = html_lib.unescape((out / "report.html").read_text())
    table = json_lib.loads((out / "report.json").read_text())["optimize"]["negotiation"]
    assert "What to negotiate" in page
    for row in table["rows"]:
        assert row["choice"] in page
    assert f"within {table['node_limit']} branch-and-bound nodes" in page
    plain = report("placement", tmp_path / "plain", plan=True)
    assert "What to negotiate" not in (plain / "report.html").read_text()
    res = runner.invoke(app, ["report", "placement", "--negotiate", "--out", str(tmp_path / "x")])
    assert res.exit_code == 2
    assert "--negotiate" in res.output
    assert "needs --plan" in res.output


def test_with_the_time_limit_used_up_the_incumbent_stands_with_a_valid_bound(monkeypatch):
    """When less than MIN_SOLVE_S of the time limit is left for the exact step (HiGHS's presolve
    alone overran a 10 s limit by 3 s on 100 jobs x 4 sites), the heuristic's plan is returned
    with the Lagrangian bound: the bound must still hold against the enumerated optimum, and the
    plan must be a checked one."""
    from advisor.optimizer import plan as plan_module

    monkeypatch.setattr(plan_module, "MIN_SOLVE_S", 1e9)  # every limit is used up
    data = _random_fleet(2)
    best, _ = enumerate_placements(data)
    case = case_from_dict(data)
    result = optimize(case, time_limit_s=60.0, remedies=False)
    assert result.status in ("feasible", "optimal")
    assert result.upper_bound >= best * (1 - 1e-9)
    assert result.objective <= best * (1 + 1e-9) + 1e-6
    assert _capacity_ok(case, result.plan)
    assert _plan_screens_safe(data, result.plan)
    assert any("time limit" in n for n in result.notes)


def test_among_plans_of_equal_value_the_fewest_gpus_change():
    """The tie-break's third criterion. Site sb's power (30.0001 MW at efficiency 0.7) binds;
    job a (priority 2, 700 W GPUs) and job b (priority 1, 350 W GPUs) give the same value per
    watt, so every plan with 2 N_a + N_b = 60 000 (= floor(30.0001e6 * 0.7 / 350)) is optimal.
    The fewest GPUs changed is the most GPUs in all: N_b at its request 30 000, N_a 15 000
    (derived here; the modes do not bind at 500 mHz)."""
    data = placement_data(limit_mhz=500.0)
    data["gpu_models"] = {"half": {"tdp_w": 350.0, "idle_w": 50.0}}
    data["sites"]["sb"].update(capacity_mw=30.0001, base_load_mw=0.0, efficiency=0.7)
    data["jobs"] = [
        dict(_job("a", "sb", ["sb"], 20_000, 3.0, 0.5), priority=2.0),
        dict(_job("b", "sb", ["sb"], 30_000, 5.0, 0.5), gpu_model="half"),
    ]
    result = optimize(case_from_dict(data), remedies=False)
    assert result.objective == pytest.approx(60_000)
    gpus = dict(zip(result.plan["job"], result.plan["n_gpu"], strict=True))
    assert gpus == {"a": 15_000, "b": 30_000}
    # the stage itself, from another plan of the same value (a 20 000, b 20 000: 40 000 GPUs),
    # which HiGHS's vertex does not happen to give here
    from advisor.optimizer.discrete import Solution
    from advisor.optimizer.plan import _build, _fewest_gpus_changed, _placing

    case = case_from_dict(data)
    pl = _placing(case)
    p = _build(case, Study.from_case(pl.expanded), pl=pl)
    z, m = np.zeros(p.opts.job.size), np.zeros(p.opts.job.size)
    first = [int(p.opts.of(j)[0]) for j in range(2)]
    z[first], m[first] = 1.0, [20_000, 20_000]
    other = Solution("feasible", 60_000.0, None, z, m, 0.0, "equal value, fewer GPUs")
    more = _fewest_gpus_changed(p, other, 60_000.0 - 1e-6, None)
    assert list(more.m[first]) == [15_000, 30_000]


@pytest.mark.parametrize("seed", range(6))
def test_a_plan_asked_within_a_gap_is_within_it_of_the_enumerated_optimum(seed):
    """``gap``: the search stops at a plan proven within the gap asked. Against the enumeration
    (module doc): the plan is worth at least (1 - gap) of the optimum, the bound reported is at
    least the optimum, the gap reported is (bound - value) / bound and within the one asked, and
    a plan stopped short of MIP_REL_GAP is ``feasible`` (never ``optimal``), with a note."""
    asked = 0.05
    data = _random_fleet(seed)
    best, _ = enumerate_placements(data)
    case = case_from_dict(data)
    result = optimize(case, remedies=False, gap=asked)
    if best is None:
        assert result.status == "infeasible"
        return
    assert result.objective >= (1 - asked) * best - 1e-6
    assert result.objective <= best * (1 + 1e-9) + 1e-6
    assert result.upper_bound >= best * (1 - 1e-9)
    assert result.gap == pytest.approx(
        (result.upper_bound - result.objective) / result.upper_bound, abs=1e-12
    )
    assert result.gap <= asked
    stopped = any(n.startswith("the search stopped within the gap asked") for n in result.notes)
    if result.gap > 1e-7:
        assert result.status == "feasible"
    if result.status == "feasible":
        assert stopped
    assert _capacity_ok(case, result.plan)
    assert _plan_screens_safe(data, result.plan)


def test_the_gap_is_checked():
    case = case_from_dict(_random_fleet(0))
    with pytest.raises(ValueError, match="gap must be in"):
        optimize(case, remedies=False, gap=1.0)
    res = runner.invoke(app, ["optimize", "placement", "--gap", "-0.1"])
    assert res.exit_code == 2
    assert "--gap" in res.output
