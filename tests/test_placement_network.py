"""Placement on a network grid (issue 17, item 4): candidate sites are buses.

The placement is planned on the network's response at each candidate bus, linearised about the
*requested* fleet's operating point (every site's mean draw at its requested bus); the placed
plan is then screened again at its own operating point (its mean draws at its planned buses).

Reference: the same optimiser on each case with the moving job pinned to one candidate bus (a
schema-v1 job, no placement code), every one on the same linearisation (the request's), so that
the placement's optimum must be the best of them: the site axis adds nothing but the choice.
"""

from __future__ import annotations

import copy
import json

import pytest
from typer.testing import CliRunner

from advisor import optimize
from advisor.case import case_from_dict, read_case_data
from advisor.cli import app

pytestmark = pytest.mark.slow  # each network plan loads and solves the model (10-60 s)

runner = CliRunner()
CANDIDATES = ["bus12", "bus3", "bus24"]


@pytest.fixture(scope="module")
def network_data():
    """Two 150 000-GPU campuses of cases/ieee39-network.yaml at 7 mHz (the request, 8.4 and 7.8
    mHz alone, does not fit); frontier may run at bus 12 (requested), 3 or 24."""
    data, _ = read_case_data("cases/ieee39-network.yaml")
    data = copy.deepcopy(data)
    data["schema_version"] = 2
    data["max_deviation_mhz"] = 7.0
    data["jobs"] = data["jobs"][:2]
    for job in data["jobs"]:
        job["min_gpus"] = 0
    data["jobs"][0]["sites"] = list(CANDIDATES)
    return data


@pytest.fixture(scope="module")
def placed(network_data):
    return optimize(case_from_dict(network_data, "placement.yaml"), remedies=False)


def test_the_network_placement_is_the_best_pinned_plan_on_the_same_linearisation(
    network_data, placed
):
    from advisor.network.lines import case_network, network_study
    from advisor.optimizer.plan import _optimize

    case = case_from_dict(network_data)
    model = case_network(case)  # the request's operating point
    values = {}
    for bus in CANDIDATES:
        pinned = copy.deepcopy(network_data)
        pinned["jobs"][0].update(site=bus, sites=None)
        pinned["schema_version"] = 1
        one = case_from_dict(pinned)
        values[bus] = _optimize(one, network_study(one, model), None, False).objective
    # the plan held at its own operating point at the first try (no re-plan): it is the plan
    # of the request's linearisation, which the pinned plans share
    assert any("screened again" in n and "within the limit" in n for n in placed.notes)
    assert placed.status == "optimal"
    best = max(values, key=values.get)
    assert placed.objective == pytest.approx(values[best], rel=1e-7)
    assert placed.plan.iloc[0].site == best
    assert placed.objective > values["bus12"]  # placement is worth something here


def test_the_placed_plan_holds_at_its_own_operating_point(placed, network_data):
    """Both figures reported: the least margin on the linearisation it was planned on, and the
    margin at its own operating point, where the network screen of the placed plan is safe."""
    from advisor.network.screen import network_screen
    from advisor.simulate import planned_case

    case = case_from_dict(network_data)
    check = network_screen(planned_case(case, placed))
    assert check.safe
    note = next(n for n in placed.notes if "screened again" in n)
    assert "on the linearisation it was planned on" in note
    assert placed.least_margin_mhz is not None
    assert placed.least_margin_mhz >= 0.0


def test_validate_checks_the_placed_plan(tmp_path, network_data, placed):
    """``advisor validate --plan``: the job simulated at its planned bus and size, about the
    plan's operating point; the swing is the plan's GPUs x (700 - 100) W / 0.9."""
    path = tmp_path / "placement.yaml"
    import yaml

    path.write_text(yaml.safe_dump(network_data))
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(placed.to_dict()))
    res = runner.invoke(
        app,
        ["validate", str(path), "--plan", str(plan), "--job", "frontier", "--periods", "2.5",
         "--duration", "20", "--settle", "10", "--format", "json"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    n = int(placed.plan.iloc[0].n_gpu)
    assert out["jobs"]["frontier"]["swing_w"] == pytest.approx(n * 600.0 / 0.9, rel=1e-9)
    text = json.dumps(out)
    bus = network_data["sites"][placed.plan.iloc[0].site]["bus"]
    assert f"bus {bus}" in text or f'"{bus}"' in text


def test_a_bad_plan_file_is_refused_with_its_field(tmp_path, network_data, placed):
    path = tmp_path / "placement.yaml"
    import yaml

    path.write_text(yaml.safe_dump(network_data))
    bad = placed.to_dict()
    bad["plan"][0]["site"] = "bus16"  # not among frontier's candidates
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(bad))
    res = runner.invoke(
        app,
        ["validate", str(path), "--plan", str(plan), "--job", "frontier", "--periods", "2.5"],
    )
    assert res.exit_code == 2
    assert f"{plan}: plan[0].site: not a site the job may run at" in res.output
    assert "Traceback" not in res.output
