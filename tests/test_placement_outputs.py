"""Placement in the outputs (issue 17, item 3): the screen's capacity table, the CLI tables, the
report's placement section and figure, and the packaged example ``cases/placement.yaml``.

Hand calculation of a site's use (the case's fields, issue 17's definition): its GPUs are the sum
of its jobs' ``gpus``; its grid-side peak power is every GPU computing at its TDP through the
site's power-chain efficiency, plus the site's own ``base_load_mw``:

    peak_mw_s = sum_{j at s} gpus_j * tdp_j / efficiency_s / 1e6 + base_load_mw_s.

The built-in H100 is 700 W at TDP (``gpu_models`` of the case format), so 20 000 H100s at a 0.9
site draw 20 000 * 700 / 0.9 = 15.556 MW.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from advisor import screen
from advisor.case import case_from_dict
from advisor.cli import app
from tests.test_placement import _job, moving_atlas_data, placement_data

runner = CliRunner()

H100_TDP_W = 700.0


def _over_capacity(limit_mhz: float = 20.0) -> dict:
    """Two jobs: atlas asks 60 000 GPUs at sa, which holds 50 000 (placement_data); b1 20 000 at
    sb (30 MW, 4 MW of it base load); sc has no capacity and no job."""
    data = placement_data(limit_mhz)
    data["jobs"] = [
        _job("atlas", "sa", ["sa", "sb"], 60_000, 3.0, 0.5),
        _job("b1", "sb", ["sb"], 20_000, 5.0, 0.5),
    ]
    return data


def _write(tmp_path, data: dict, name: str = "case.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_screen_reports_each_sites_use_against_a_hand_calculation():
    """Module doc: sa 60 000 GPUs of 50 000 (120 %), over; its peak 60 000 * 700 / 0.9 W with no
    MW capacity; sb 20 000 * 700 / 0.9 W + 4 MW of 30 MW, within; sc empty."""
    case = case_from_dict(_over_capacity())
    assert case.gpu("H100").tdp_w == H100_TDP_W
    res = screen(case)
    by_site = {r["site"]: r for r in res.capacity}
    assert list(by_site) == ["sa", "sb", "sc"]
    sa, sb, sc = by_site["sa"], by_site["sb"], by_site["sc"]
    assert sa["gpus"] == 60_000
    assert sa["capacity_gpus"] == 50_000
    assert sa["gpu_share"] == pytest.approx(1.2, rel=1e-12)
    assert sa["peak_mw"] == pytest.approx(60_000 * 700 / 0.9 / 1e6, rel=1e-12)
    assert sa["capacity_mw"] is None
    assert sa["mw_share"] is None
    assert sa["within"] is False
    sb_mw = 20_000 * 700 / 0.9 / 1e6 + 4.0  # 19.556 MW
    assert sb["gpus"] == 20_000
    assert sb["peak_mw"] == pytest.approx(sb_mw, rel=1e-12)
    assert sb["mw_share"] == pytest.approx(sb_mw / 30.0, rel=1e-12)
    assert sb["capacity_gpus"] is None
    assert sb["gpu_share"] is None
    assert sb["within"] is True
    assert sc["gpus"] == 0
    assert sc["peak_mw"] == 0.0
    assert sc["within"] is True
    assert res.capacity_within is False
    out = res.to_dict()["capacity"]
    assert out["within"] is False
    assert "not a stability limit" in out["note"]
    assert [r["site"] for r in out["sites"] if not r["within"]] == ["sa"]


def test_a_broken_capacity_does_not_change_the_modal_verdict_or_the_exit_code(tmp_path):
    """The same fleet with and without the capacities: the job and fleet tables and ``safe`` are
    the same; ``--check`` exits by the modal verdict alone (0 where every mode passes at a
    500 mHz limit, 1 at 20 mHz where atlas is on m1's band), the capacity reported either way."""
    for limit, code in ((500.0, 0), (20.0, 1)):
        data = _over_capacity(limit)
        plain = copy.deepcopy(data)
        plain["sites"]["sa"].pop("capacity_gpus")
        plain["sites"]["sb"].pop("capacity_mw")
        plain["sites"]["sb"].pop("base_load_mw")
        with_cap, without = screen(case_from_dict(data)), screen(case_from_dict(plain))
        assert without.capacity is None
        assert with_cap.safe == without.safe == (code == 0)
        assert with_cap.jobs.equals(without.jobs)
        assert with_cap.fleet.equals(without.fleet)
        path = _write(tmp_path, data, f"cap{code}.yaml")
        res = runner.invoke(app, ["screen", str(path), "--check", "--format", "json"])
        assert res.exit_code == code, res.output
        assert json.loads(res.stdout)["capacity"]["within"] is False
        res = runner.invoke(app, ["screen", str(path), "--check"])
        assert res.exit_code == code, res.output
        assert "OVER CAPACITY: sa asks 60,000 GPUs of 50,000." in res.output
        assert "not a stability limit" in res.output


def test_the_screen_table_shows_the_capacity_table(tmp_path):
    """GPUs of their capacity with the share, MW with base load of its capacity, and a site
    without a capacity says so; a case with no capacity has no such table or key (v1 output
    unchanged)."""
    res = runner.invoke(
        app, ["screen", str(_write(tmp_path, _over_capacity()))], env={"COLUMNS": "160"}
    )
    assert res.exit_code == 0, res.output
    text = res.output
    assert "Sites, capacity use as requested" in text
    assert "60,000 of 50,000 (120 %)" in text
    assert f"{20_000 * 700 / 0.9 / 1e6 + 4.0:.1f} of 30.0 (65 %)" in text  # 19.6 of 30.0
    assert "20,000 (no capacity)" in text
    plain = runner.invoke(app, ["screen", "fleet"], env={"COLUMNS": "160"})
    assert "capacity" not in plain.output
    assert "capacity" not in json.loads(
        runner.invoke(app, ["screen", "fleet", "-f", "json"]).stdout
    )


@pytest.mark.network
def test_the_network_screen_reports_capacity_too():
    """On a network grid (the IEEE 39-bus ANDES model of tests/test_network.py): frontier's
    1 000 000 GPUs at bus12, which holds 900 000, reported over (1.111) and, by the module doc's
    sum, 1e6 * 700 / 0.9 W at bus12; the modal verdict is the same as without the capacity."""
    pytest.importorskip("andes")
    from advisor.network import load_network
    from advisor.network.screen import network_screen
    from tests.test_network import CASE, NETWORK_CASE

    model = load_network(CASE)
    data = copy.deepcopy(NETWORK_CASE)
    data["schema_version"] = 2
    data["sites"]["bus12"]["capacity_gpus"] = 900_000
    res = network_screen(case_from_dict(data), model=model)
    plain = network_screen(case_from_dict(NETWORK_CASE), model=model)
    bus12 = {r["site"]: r for r in res.capacity}["bus12"]
    assert bus12["gpus"] == 1_000_000
    assert bus12["gpu_share"] == pytest.approx(1e6 / 900_000, rel=1e-12)
    assert bus12["peak_mw"] == pytest.approx(1e6 * 700 / 0.9 / 1e6, rel=1e-12)
    assert bus12["within"] is False
    assert res.to_dict()["capacity"]["within"] is False
    assert plain.capacity is None
    assert res.safe == plain.safe
    assert res.fleet.equals(plain.fleet)


def _moving() -> dict:
    """tests/test_placement.py's resonant atlas at sc (m2's resonance, T = 1/0.6 s), free to move
    to sa (capacity 100 000 GPUs): the plan moves it whole (that test proves it)."""
    return moving_atlas_data()


def test_the_optimize_table_shows_the_planned_site_and_the_capacity_use(tmp_path):
    """The plan's row names the site and the one asked where it moved; the sites' use as planned
    by the module doc's sum: sa 40 000 of 100 000 GPUs (40 %), sb its 4 MW of base load of 30 MW
    (13 %); the JSON still serialises (no NaN), with both sites in the plan."""
    path = _write(tmp_path, _moving())
    res = runner.invoke(app, ["optimize", str(path)], env={"COLUMNS": "160"})
    assert res.exit_code == 0, res.output
    row = next(
        line
        for line in res.output.splitlines()
        if line.startswith("│ atlas") and "GPUs" not in line
    )
    assert "sa (asked sc)" in row
    assert "Sites, capacity use as planned" in res.output
    assert "40,000 of 100,000 (40 %)" in res.output
    assert f"{4.0:.1f} of 30.0 ({100 * 4.0 / 30.0:.0f} %)" in res.output
    res = runner.invoke(app, ["optimize", str(path), "--format", "json"])
    assert res.exit_code == 0, res.output
    plan = json.loads(res.stdout)["plan"]
    assert [(r["site"], r["requested_site"]) for r in plan] == [("sa", "sc")]


def test_a_job_kept_at_its_site_shows_the_site_alone():
    """The packaged fleet (schema v1): every job at its own site, no capacity table."""
    res = runner.invoke(app, ["optimize", "fleet"], env={"COLUMNS": "160"})
    assert res.exit_code == 0, res.output
    assert re.search(r"│ atlas +│ dakota +│ 60,000", res.output)
    assert "(asked " not in res.output
    assert "capacity use" not in res.output


def test_an_infeasible_capacity_is_printed_not_a_traceback(tmp_path):
    """tests/test_placement.py's two whole jobs at sb: 40 000 H100s need 40 000 * 700 / 0.9 W
    + 4 MW = 35.1 MW of its 30 MW; the table names it (exit 1), each job's 15.6 MW."""
    data = placement_data(limit_mhz=500.0)
    data["jobs"] = [
        _job("b1", "sb", ["sb"], 20_000, 3.0, 0.5, 20_000),
        _job("b2", "sb", ["sb"], 20_000, 5.0, 0.5, 20_000),
    ]
    res = runner.invoke(app, ["optimize", str(_write(tmp_path, data))], env={"COLUMNS": "200"})
    assert res.exit_code == 1, res.output
    assert res.exception is None or isinstance(res.exception, SystemExit)
    need = 40_000 * 700 / 0.9 / 1e6 + 4.0
    assert f"site sb needs {need:,.1f} MW of its 30 MW (capacity_mw)" in res.output
    assert f"b1 {20_000 * 700 / 0.9 / 1e6:,.1f} MW" in res.output


def test_the_packaged_placement_example_moves_jobs_and_keeps_more_than_fixed_sites():
    """cases/placement.yaml (schema v2, four sites with capacities, five jobs with candidate
    sites, costs with move_per_gpu_day): its plan is the optimum of tests/test_placement.py's
    enumeration (every site and schedule per job, whole sizes by scipy's milp), moves at least
    one job, keeps every capacity, and is worth more than the best plan with every job pinned
    to its requested site (the same enumeration with no candidates)."""
    from advisor import optimize
    from advisor.case import load_case, packaged_cases
    from tests.test_placement import enumerate_placements

    data = yaml.safe_load(packaged_cases()["placement"].read_text(encoding="utf-8"))
    case = load_case("placement")
    assert case.schema_version == 2
    assert len(case.sites) >= 3
    assert all(s.capacity_gpus or s.capacity_mw for s in case.sites.values())
    assert all(len(j.candidate_sites) > 1 for j in case.jobs)
    assert case.costs.move_per_gpu_day > 0
    best, _ = enumerate_placements(data)
    pinned = copy.deepcopy(data)
    for job in pinned["jobs"]:
        job["sites"] = None
    fixed, _ = enumerate_placements(pinned)
    result = optimize(case, remedies=False)
    assert result.status == "optimal"
    assert result.objective == pytest.approx(best, rel=1e-7)
    assert result.objective > fixed * 1.05  # placement is worth more than 5 % here
    plan = result.plan
    assert (plan["site"] != plan["requested_site"]).any()
    assert screen(case).capacity_within  # the request keeps the capacities too
    from advisor.report import planned_capacity

    assert all(r["within"] for r in planned_capacity(result))


@pytest.fixture(scope="module")
def placement_report(tmp_path_factory):
    from advisor.report import report

    return report("placement", tmp_path_factory.mktemp("r") / "placement", plan=True)


def _hand_use(case, sites: list[str], gpus: list[int]) -> dict[str, tuple[int, float]]:
    """Module doc: per site, its GPUs and sum gpus * tdp / efficiency / 1e6 + base_load_mw."""
    out = {}
    for name, spec in case.sites.items():
        at = [(job, n) for job, s, n in zip(case.jobs, sites, gpus, strict=True) if s == name]
        mw = sum(n * case.gpu(job.gpu_model).tdp_w for job, n in at) / spec.efficiency / 1e6
        out[name] = (sum(n for _, n in at), mw + (spec.base_load_mw or 0.0))
    return out


def test_the_report_has_a_placement_section_with_the_hand_calculated_use(placement_report):
    """report.json's ``placement``: each job's requested and planned site and size as in the
    plan; each site's GPUs and peak MW, requested and planned, by the module doc's sum; the HTML
    has the section, both tables and Figure 4 (a fourth inline SVG)."""
    from advisor.case import load_case

    case = load_case("placement")
    data = json.loads((placement_report / "report.json").read_text())
    place, plan = data["placement"], data["optimize"]["plan"]
    assert [j["site"] for j in place["jobs"]] == [r["site"] for r in plan]
    assert [j["requested_site"] for j in place["jobs"]] == [j.site for j in case.jobs]
    assert [j["n_gpu"] for j in place["jobs"]] == [r["n_gpu"] for r in plan]
    req = _hand_use(case, [j.site for j in case.jobs], [j.gpus for j in case.jobs])
    got = _hand_use(case, [r["site"] for r in plan], [r["n_gpu"] for r in plan])
    for which, hand in (("requested", req), ("planned", got)):
        for row in place[which]:
            gpus, mw = hand[row["site"]]
            assert row["gpus"] == gpus, (which, row)
            assert row["peak_mw"] == pytest.approx(mw, rel=1e-12), (which, row)
            cap = case.sites[row["site"]]
            ok = (cap.capacity_gpus is None or gpus <= cap.capacity_gpus) and (
                cap.capacity_mw is None or mw <= cap.capacity_mw
            )
            assert row["within"] is ok
    page = (placement_report / "report.html").read_text()
    assert "Placement: where each job runs, within the sites' capacities" in page
    assert "The plan moves atlas, cirrus, delta from their requested sites" in page
    assert page.count("<svg") == 4
    assert "Figure 4. Placement" in page
    texas_gpus, texas_mw = got["texas"]
    assert f"<td>{texas_gpus:,d}</td>" in page
    assert f"<td>{texas_mw:,.1f}</td>" in page
    assert "not a stability limit" in page
    assert '<td class="t">dakota, texas</td>' in page  # atlas's candidate sites, in the inputs


def test_the_placement_figure_draws_the_sites_use_and_the_moves():
    """The figure's data: the GPU panel's bars are the requested then the planned GPUs per site,
    the MW panel's the peak MW, the black ticks the capacities where a site has one, and one
    arrow per moved job (a hand-made fleet: two sites, one job moved, one kept)."""
    from advisor import plots

    requested = [
        {"site": "sa", "gpus": 60_000, "peak_mw": 46.7, "capacity_gpus": 50_000,
         "capacity_mw": None},
        {"site": "sb", "gpus": 20_000, "peak_mw": 19.6, "capacity_gpus": None,
         "capacity_mw": 30.0},
    ]  # fmt: skip
    planned = [dict(requested[0], gpus=40_000, peak_mw=31.1), dict(requested[1], gpus=40_000)]
    jobs = [
        {"job": "atlas", "requested_site": "sa", "site": "sb", "candidate_sites": ["sa", "sb"],
         "requested_gpus": 60_000, "n_gpu": 20_000},
        {"job": "b1", "requested_site": "sb", "site": "sb", "candidate_sites": ["sb"],
         "requested_gpus": 20_000, "n_gpu": 20_000},
    ]  # fmt: skip
    fig = plots.placement_figure(requested, planned, jobs)
    try:
        gpu_ax, mw_ax, job_ax = fig.axes
        assert [p.get_width() for p in gpu_ax.patches] == [60_000, 20_000, 40_000, 40_000]
        assert [p.get_width() for p in mw_ax.patches] == [46.7, 19.6, 31.1, 19.6]
        (ticks,) = [ln for ln in gpu_ax.lines if ln.get_marker() == "|"]
        assert list(ticks.get_xdata()) == [50_000]
        (ticks,) = [ln for ln in mw_ax.lines if ln.get_marker() == "|"]
        assert list(ticks.get_xdata()) == [30.0]
        arrows = [t for t in job_ax.texts if getattr(t, "arrow_patch", None) is not None]
        assert len(arrows) == 1
        assert arrows[0].xy == (1, 0)  # atlas (row 0) to sb (column 1)
        assert "20,000 of 60,000" in [t.get_text() for t in job_ax.texts]
    finally:
        plots.plt.close(fig)


def test_a_v1_report_has_no_placement_section(tmp_path):
    """The packaged fleet (schema v1, no candidates, no capacity), planned: no placement key,
    section, capacity table or fourth figure."""
    from advisor.report import report

    out = report("fleet", tmp_path / "fleet", plan=True)
    page = (out / "report.html").read_text()
    data = json.loads((out / "report.json").read_text())
    assert "placement" not in data
    assert "capacity" not in data["screen"]
    assert "Placement" not in page
    assert "capacity" not in page.lower()
    assert page.count("<svg") == 3


def test_a_report_without_a_plan_shows_the_capacity_use_as_requested(tmp_path):
    """No --plan, a request over sa's capacity: section 1 carries the sites' use and says it is
    over capacity, reported, not refused; the verdict banner is the modal one."""
    from advisor.report import report

    path = _write(tmp_path, _over_capacity(500.0))
    out = report(path, tmp_path / "r")
    page = (out / "report.html").read_text()
    assert "Each site's use of its capacities as requested" in page
    assert "Over capacity as requested: sa</b> (reported, not refused)" in page
    assert "As requested: every job and the fleet are within the limit" in page
    assert "Placement: where each job runs" not in page


def test_an_infeasible_capacity_report_names_the_site(tmp_path):
    """tests/test_placement.py's two whole jobs at sb (35.1 MW of its 30 MW): the report's
    diagnosis names the site's capacity (it raised KeyError before)."""
    from advisor.report import report

    data = placement_data(limit_mhz=500.0)
    data["jobs"] = [
        _job("b1", "sb", ["sb"], 20_000, 3.0, 0.5, 20_000),
        _job("b2", "sb", ["sb"], 20_000, 5.0, 0.5, 20_000),
    ]
    out = report(_write(tmp_path, data), tmp_path / "r", plan=True)
    page = (out / "report.html").read_text()
    need = 40_000 * 700 / 0.9 / 1e6 + 4.0
    assert "No plan fits" in page
    assert f"site sb needs {need:,.1f} MW of its 30 MW (capacity_mw)" in page


def test_committed_placement_outputs_are_current(close_tree):
    """reports/placement-optimize.json and the placement report are generated by
    reports/regenerate.sh (a regression guard; the numbers are checked above against the
    enumeration and the hand calculation): the plan and its instructions match the code's."""
    from advisor import optimize

    reports = Path(__file__).resolve().parents[1] / "reports"
    committed = json.loads((reports / "placement-optimize.json").read_text())
    current = optimize("placement").to_dict()
    assert committed["status"] == current["status"]
    assert current["objective"] == pytest.approx(committed["objective"], rel=1e-9)
    close_tree(current["plan"], committed["plan"], path="plan")
    assert [r["detail"] for r in committed["instructions"]] == [
        r["detail"] for r in current["instructions"]
    ]
    text = (reports / "placement-optimize.txt").read_text()
    assert "atlas  │ texas (asked dakota)" in text
    assert "Sites, capacity use as planned" in text


ROOT = Path(__file__).resolve().parents[1]


def test_the_readme_placement_example_is_what_the_command_prints():
    """Every line of the README's `advisor optimize placement` block is in the command's
    output (the README's status line without its solve time)."""
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```\n\$ advisor optimize placement\n(.*?)```", readme, flags=re.S)
    assert block, "README lost its placement example"
    res = runner.invoke(app, ["optimize", "placement"], env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    printed = [line.rstrip() for line in res.output.splitlines()]
    for line in block.group(1).strip().splitlines():
        assert any(line in p for p in printed), line


#: The schema-v2 errors docs/case-format.md lists: (change to cases/placement.yaml).
DOC_ERRORS = [
    lambda d: d.pop("schema_version"),
    lambda d: d.update(schema_version=3),
    lambda d: d["jobs"][0]["sites"].append("nowhere"),
    lambda d: d["jobs"][0]["sites"].append("texas"),
    lambda d: d["jobs"][0].update(sites=["texas"]),
    lambda d: d["jobs"][0].update(sites=[]),
    lambda d: d["sites"]["dakota"].update(capacity_gpus=0),
    lambda d: d["sites"]["ohio"].update(capacity_mw=-5),
    lambda d: d["sites"]["ohio"].update(base_load_mw=80),
    lambda d: d["costs"].update(move_per_gpu_day=-1),
]


@pytest.mark.parametrize("change", DOC_ERRORS)
def test_the_case_format_lists_the_placement_errors_as_printed(tmp_path, change):
    """Each error docs/case-format.md shows for a schema-v2 field is the line the command
    prints (its first line, after the file), with exit 2; and the section names every v2
    field."""
    from advisor.case import packaged_cases

    doc = (ROOT / "docs" / "case-format.md").read_text(encoding="utf-8")
    section = doc[doc.index("## Placement: candidate sites and capacities (schema v2)") :]
    for field in ("capacity_gpus", "capacity_mw", "base_load_mw", "jobs[i].sites",
                  "move_per_gpu_day", "schema_version"):  # fmt: skip
        assert f"`{field}" in section or f".{field}`" in section, field
    data = yaml.safe_load(packaged_cases()["placement"].read_text(encoding="utf-8"))
    change(data)
    path = _write(tmp_path, data, "bad.yaml")
    res = runner.invoke(app, ["screen", str(path)])
    assert res.exit_code == 2, res.output
    first = res.stderr.splitlines()[0]
    message = first.split(f"{path}: ", 1)[1]
    assert " ".join(message.split()) in " ".join(section.split()), message


def test_the_capacity_table_as_csv(tmp_path):
    """``--format csv --table capacity``: one row per site, the module doc's numbers (sa 60 000
    GPUs, 1.2 of its capacity, over; sb 20 000 * 700 / 0.9 W + 4 MW); refused (exit 2, nothing
    on standard output) for a case without a capacity."""
    import csv
    import io

    path = _write(tmp_path, _over_capacity())
    res = runner.invoke(app, ["screen", str(path), "--format", "csv", "--table", "capacity"])
    assert res.exit_code == 0, res.output
    rows = {r["site"]: r for r in csv.DictReader(io.StringIO(res.stdout))}
    assert list(rows) == ["sa", "sb", "sc"]
    assert int(rows["sa"]["gpus"]) == 60_000
    assert float(rows["sa"]["gpu_share"]) == pytest.approx(1.2, rel=1e-9)
    assert rows["sa"]["within"] == "False"
    assert float(rows["sb"]["peak_mw"]) == pytest.approx(20_000 * 700 / 0.9 / 1e6 + 4.0, rel=1e-9)
    assert rows["sb"]["capacity_gpus"] == ""
    res = runner.invoke(app, ["screen", "fleet", "--format", "csv", "--table", "capacity"])
    assert res.exit_code == 2
    assert res.stdout == ""
    assert "no site of the case has a capacity" in res.stderr
