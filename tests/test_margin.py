"""The planning margin (issue 18, items 1-3): the verdict, the plan and the validation block.

References are the paper's equations written out again in :mod:`tests.paper_reference` (eq. 5
for the modal gain, the square wave's lines of Sec. III-D), never the package's own output: a
fleet is sized from them to sit between the planning limit and the limit.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from advisor import screen
from advisor.case import case_from_dict
from advisor.cli import app
from advisor.errors import CaseError
from advisor.margin import with_margin_share
from tests import paper_reference as ref

runner = CliRunner()

LIMIT_MHZ = 50.0
T1, T2, DUTY = 2.2, 1.3, 0.8  # two jobs off the 0.6 Hz resonance, one on each side


def two_area(limit_mhz: float = LIMIT_MHZ, harmonics: int = 1, **top) -> dict:
    """The paper's IEEE 39-bus reduction (Table II) with two alternative dampings and two jobs
    at bus 12 (new_england), observed at new_england: ``envelope`` rule, ``harmonics`` lines."""
    return {
        "name": "margin test",
        "max_deviation_mhz": limit_mhz,
        "rule": "envelope",
        "harmonics": harmonics,
        "areas": {
            "new_england": {"kinetic_energy_gws": ref.E1_J / 1e9},
            "new_york": {"kinetic_energy_gws": ref.E2_J / 1e9},
        },
        "modes": [
            {
                "name": "z05",
                "frequency_hz": ref.FK_HZ,
                "damping_ratio": 0.05,
                "between": [["new_england"], ["new_york"]],
            },
            {
                "name": "z10",
                "frequency_hz": ref.FK_HZ,
                "damping_ratio": 0.10,
                "between": [["new_england"], ["new_york"]],
            },
        ],
        "observe": ["new_england"],
        "sites": {"bus12": {"area": "new_england", "efficiency": ref.ETA}},
        "jobs": [
            {
                "name": "a",
                "site": "bus12",
                "gpu_model": "H100",
                "gpus": 1000,
                "iteration_period_s": T1,
                "duty": DUTY,
            },
            {
                "name": "b",
                "site": "bus12",
                "gpu_model": "H100",
                "gpus": 1000,
                "iteration_period_s": T2,
                "duty": DUTY,
            },
        ],
        **top,
    }


def per_gpu_hz(period_s: float, zeta: float, harmonics: int = 1) -> float:
    """Envelope deviation per GPU, eq. (5) times the square wave's lines, summed [Hz]."""
    return float(ref.per_gpu_lines_hz(period_s, DUTY, harmonics, ref.FK_HZ, zeta).sum())


def sized(data: dict, target_mhz: float, zeta: float = 0.05) -> tuple[dict, float]:
    """The case with both jobs at one size N putting the fleet at about ``target_mhz`` on the
    mode of damping ``zeta``; and the fleet's deviation there from the paper's equations [mHz]."""
    c = per_gpu_hz(T1, zeta) + per_gpu_hz(T2, zeta)
    n = math.floor(target_mhz * 1e-3 / c)
    out = copy.deepcopy(data)
    for job in out["jobs"]:
        job["gpus"] = n
    return out, n * c * 1e3


def fleet_row(result, mode: str) -> dict:
    rows = [r for r in result.to_dict()["fleet"] if r["mode"] == mode]
    assert len(rows) == 1
    return rows[0]


def test_fleet_safe_at_the_limit_is_unsafe_with_a_margin():
    """The fleet at 47 mHz (eq. 5): within the 50 mHz limit, over 50 * (1 - 0.1) = 45 mHz."""
    data, expected = sized(two_area(), 47.0)
    assert 45.0 < expected < 50.0
    plain = screen(case_from_dict(data))
    row = fleet_row(plain, "z05")
    assert row["deviation_mhz"] == pytest.approx(expected, rel=1e-9)
    assert row["verdict"] == "safe"
    assert row["margin_kept_mhz"] == 0.0
    assert row["margin_mhz"] == pytest.approx(LIMIT_MHZ - expected, rel=1e-9)

    kept = screen(case_from_dict({**data, "planning_margin_share": 0.1}))
    row = fleet_row(kept, "z05")
    assert row["verdict"] == "unsafe"
    assert row["limit_mhz"] == LIMIT_MHZ
    assert row["margin_kept_mhz"] == pytest.approx(5.0, rel=1e-12)
    assert row["margin_mhz"] == pytest.approx(45.0 - expected, rel=1e-9)
    assert not kept.safe
    # each job alone is at about half the fleet: safe either way, its margin left 45 - its own
    for r in kept.to_dict()["jobs"]:
        assert r["verdict"] == "safe"
        assert r["margin_mhz"] == pytest.approx(45.0 - r["deviation_mhz"], rel=1e-9)
    # the same margin in mHz
    mhz = screen(case_from_dict({**data, "planning_margin_mhz": 5.0}))
    assert fleet_row(mhz, "z05")["verdict"] == "unsafe"
    assert fleet_row(mhz, "z05")["margin_kept_mhz"] == pytest.approx(5.0, rel=1e-12)


def test_job_verdict_size_and_danger_bands_use_the_reduced_limit():
    """One job alone: unsafe when eq. (5) puts it between 45 and 50 mHz; N* rule is 45 mHz over
    its deviation per GPU; the danger band's edges are where eq. (5) gives 45 mHz."""
    data = two_area(harmonics=1)
    c = per_gpu_hz(T1, 0.05)
    n = math.floor(47e-3 / c)
    data["jobs"] = [{**data["jobs"][0], "gpus": n}]
    kept = screen(case_from_dict({**data, "planning_margin_share": 0.1}))
    row = next(r for r in kept.to_dict()["jobs"] if r["mode"] == "z05")
    assert row["verdict"] == "unsafe"
    assert row["n_star_harmonic"] == pytest.approx(45e-3 / c, rel=1e-9)
    bands = row["danger_bands"]
    assert bands, "a job over the planning limit at its own period has a band around it"
    for lo, hi in bands:
        for edge in (lo, hi):
            if 1.0 < edge < 10.0:  # not the end of the scan
                assert n * per_gpu_hz(edge, 0.05) * 1e3 == pytest.approx(45.0, rel=1e-6)
    plain = screen(case_from_dict(data))
    wide = next(r for r in plain.to_dict()["jobs"] if r["mode"] == "z05")["danger_bands"]
    assert wide
    assert wide[0][0] > bands[0][0]
    assert wide[0][1] < bands[0][1]


def test_a_mode_margin_overrides_the_cases_for_that_mode():
    """z10's fleet deviation (eq. 5 at zeta 0.10) is about half z05's; its own 30 mHz margin
    leaves 20 mHz, which it exceeds, while z05 keeps the case's 10 % (45 mHz)."""
    data, expected05 = sized(two_area(planning_margin_share=0.1), 40.0)
    n = data["jobs"][0]["gpus"]
    expected10 = n * (per_gpu_hz(T1, 0.10) + per_gpu_hz(T2, 0.10)) * 1e3
    assert 20.0 < expected10 < 45.0
    data["modes"][1]["planning_margin_mhz"] = 30.0
    result = screen(case_from_dict(data))
    z05, z10 = fleet_row(result, "z05"), fleet_row(result, "z10")
    assert z05["margin_kept_mhz"] == pytest.approx(5.0, rel=1e-12)
    assert z05["verdict"] == "safe"
    assert z05["deviation_mhz"] == pytest.approx(expected05, rel=1e-9)
    assert z10["margin_kept_mhz"] == pytest.approx(30.0, rel=1e-12)
    assert z10["margin_mhz"] == pytest.approx(20.0 - expected10, rel=1e-9)
    assert z10["verdict"] == "unsafe"
    # a mode's share, in place of the case's mHz
    data["modes"][1].pop("planning_margin_mhz")
    data["modes"][1]["planning_margin_share"] = 0.0
    data.pop("planning_margin_share")
    data["planning_margin_mhz"] = 12.0
    result = screen(case_from_dict(data))
    assert fleet_row(result, "z05")["margin_kept_mhz"] == pytest.approx(12.0, rel=1e-12)
    assert fleet_row(result, "z10")["margin_kept_mhz"] == 0.0


def write(tmp_path, data: dict) -> str:
    path = tmp_path / "case.yaml"
    path.write_text(json.dumps(data))  # JSON is YAML
    return str(path)


def test_cli_margin_share_beats_the_case(tmp_path):
    """--margin-share replaces the case's margins, the top-level one and each mode's."""
    data, expected = sized(two_area(planning_margin_share=0.5), 47.0)
    data["modes"][0]["planning_margin_mhz"] = 40.0
    path = write(tmp_path, data)
    out = runner.invoke(app, ["screen", path, "-f", "json"])
    assert out.exit_code == 0, out.output
    assert fleet_row_json(out.stdout, "z05")["margin_kept_mhz"] == pytest.approx(40.0)
    assert runner.invoke(app, ["screen", path, "--check"]).exit_code == 1
    out = runner.invoke(app, ["screen", path, "-f", "json", "--margin-share", "0"])
    row = fleet_row_json(out.stdout, "z05")
    assert row["margin_kept_mhz"] == 0.0
    assert row["verdict"] == "safe"
    assert runner.invoke(app, ["screen", path, "--check", "--margin-share", "0"]).exit_code == 0
    out = runner.invoke(app, ["screen", path, "-f", "json", "--margin-share", "0.1"])
    row = fleet_row_json(out.stdout, "z05")
    assert row["margin_kept_mhz"] == pytest.approx(5.0)
    assert row["verdict"] == "unsafe"
    # the table shows the margin kept and left
    table = runner.invoke(app, ["screen", path, "--margin-share", "0.1"], env={"COLUMNS": "220"})
    assert "kept mHz" in table.stdout
    assert "planning margin kept below the limit: 5" in table.stdout
    assert f"{45.0 - expected:.2f}" in table.stdout


def fleet_row_json(text: str, mode: str) -> dict:
    return next(r for r in json.loads(text)["fleet"] if r["mode"] == mode)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"planning_margin_share": 1.0}, "planning_margin_share"),
        ({"planning_margin_share": -0.1}, "planning_margin_share"),
        ({"planning_margin_share": 10}, "planning_margin_share"),
        ({"planning_margin_mhz": -1.0}, "planning_margin_mhz"),
        ({"planning_margin_mhz": 50.0}, "planning_margin_mhz"),
        ({"planning_margin_mhz": "lots"}, "planning_margin_mhz"),
    ],
)
def test_bad_margin_is_refused_with_its_field(tmp_path, change, field):
    data = {**two_area(), **change}
    with pytest.raises(CaseError, match=field):
        case_from_dict(data, "case.yaml")
    out = runner.invoke(app, ["screen", write(tmp_path, data)])
    assert out.exit_code == 2
    assert field in out.stderr
    assert "Traceback" not in out.output


def test_both_margins_are_refused_naming_both(tmp_path):
    data = two_area(planning_margin_share=0.1, planning_margin_mhz=3.0)
    out = runner.invoke(app, ["screen", write(tmp_path, data)])
    assert out.exit_code == 2
    assert "planning_margin_share" in out.stderr
    assert "planning_margin_mhz" in out.stderr
    data = two_area()
    data["modes"][1]["planning_margin_share"] = 0.1
    data["modes"][1]["planning_margin_mhz"] = 3.0
    out = runner.invoke(app, ["screen", write(tmp_path, data)])
    assert out.exit_code == 2
    assert "modes[1].planning_margin_share" in out.stderr
    assert "modes[1].planning_margin_mhz" in out.stderr
    data = two_area()
    data["modes"][0]["planning_margin_mhz"] = -2.0
    out = runner.invoke(app, ["screen", write(tmp_path, data)])
    assert out.exit_code == 2
    assert "modes[0].planning_margin_mhz" in out.stderr


@pytest.mark.parametrize("command", ["screen", "optimize"])
@pytest.mark.parametrize("value", ["1", "-0.2", "nan"])
def test_bad_margin_share_flag(tmp_path, command, value):
    out = runner.invoke(app, [command, write(tmp_path, two_area()), "--margin-share", value])
    assert out.exit_code == 2
    assert "--margin-share" in out.stderr
    assert "Traceback" not in out.output


def test_with_margin_share_keeps_the_source():
    case = case_from_dict(two_area(), "x.yaml")
    assert with_margin_share(case, 0.2).source == "x.yaml"
    assert with_margin_share(case, None) is case
    kept = screen(with_margin_share(case, 0.2)).fleet["margin_kept_mhz"].to_numpy()
    assert np.allclose(kept, 10.0, rtol=1e-12)


def test_the_case_format_example_runs(tmp_path):
    """docs/case-format.md's planning-margin example loads and keeps the margins it says."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "case-format.md").read_text()
    section = text.split("## Planning margin", 1)[1]
    example = re.search(r"```yaml\n(.*?)```", section, flags=re.S).group(1)
    path = tmp_path / "example.yaml"
    path.write_text(example)
    out = runner.invoke(app, ["screen", str(path), "-f", "json"])
    assert out.exit_code == 0, out.output
    kept = {r["mode"]: r["margin_kept_mhz"] for r in json.loads(out.stdout)["fleet"]}
    assert kept == pytest.approx({"z05": 5.0, "z10": 8.0})


# ---- item 2: the optimiser plans within the planning limits ---------------------------------
def fleet_with_options(**top) -> dict:
    """Three jobs with a few benchmarked schedules each, 6 harmonics, on the two modes."""
    data = two_area(harmonics=6, **top)
    data["jobs"] = [
        {"name": "a", "site": "bus12", "gpus": 120_000, "min_gpus": 15_000,
         "iteration_period_s": 1.66, "duty": 0.8,
         "schedule": {"kind": "options", "options": [
             {"iteration_period_s": 2.4, "duty": 0.85, "throughput": 0.9},
             {"iteration_period_s": 3.3, "duty": 0.7, "throughput": 0.8}]}},
        {"name": "b", "site": "bus12", "gpus": 90_000, "min_gpus": 0, "priority": 2.0,
         "iteration_period_s": 1.3, "duty": 0.6,
         "schedule": {"kind": "options", "options": [
             {"iteration_period_s": 5.0, "duty": 0.9, "throughput": 0.95}]}},
        {"name": "c", "site": "bus12", "gpus": 60_000, "min_gpus": 30_000,
         "iteration_period_s": 4.0, "duty": 0.5},
    ]  # fmt: skip
    return data


def enumerated_optimum(case, row_limit_hz: np.ndarray) -> float | None:
    """Best objective over every combination of options, sizes from an LP with every row r
    at most ``row_limit_hz[r]``: real sizes, so it bounds the whole-GPU optimum E from above,
    and flooring loses under one GPU per job (the pattern of tests/test_optimize.py)."""
    import itertools

    from scipy.optimize import linprog

    from advisor.coefficients import Study
    from advisor.optimizer.options import fleet_options, option_coefficients_hz

    study = Study.from_case(case)
    opts = fleet_options(case)
    k, o, _, _ = study.shape
    dev = option_coefficients_hz(study, opts.job, opts.period_s, opts.duty).reshape(k * o, -1)
    best = None
    for combo in itertools.product(*[opts.of(j) for j in range(len(case.jobs))]):
        combo = np.array(combo)
        value = [
            job.priority * min(1.0, opts.throughput[x])
            for job, x in zip(case.jobs, combo, strict=True)
        ]
        res = linprog(
            -np.array(value),
            A_ub=dev[:, combo] / row_limit_hz[:, None],  # rows in units of their own limit
            b_ub=np.ones(k * o),
            bounds=[(job.smallest_gpus, job.gpus) for job in case.jobs],
            method="highs",
        )
        if res.status == 0 and (best is None or -res.fun > best):
            best = -res.fun
    return best


def test_plan_against_enumeration_at_the_reduced_limits():
    """Per-mode margins: 10 % of 50 mHz on z05, 20 mHz on z10. The plan lands within one GPU
    per job of the enumerated optimum at 45 / 30 mHz, keeps each row's margin, and is worth
    less than the plan without margins (so the margins bind)."""
    from advisor import optimize

    data = fleet_with_options(planning_margin_share=0.1)
    data["modes"][1]["planning_margin_mhz"] = 20.0
    case = case_from_dict(data)
    limits = np.array([45e-3, 30e-3])  # rows (mode, new_england): z05, z10
    best = enumerated_optimum(case, limits)
    result = optimize(case, remedies=False)
    assert result.status == "optimal"
    slack = sum(j.priority for j in case.jobs)
    assert best - slack - 1e-6 <= result.objective <= best * (1 + 1e-7)
    kept = {r["mode"]: r for r in result.margins}
    assert kept["z05"]["margin_kept_mhz"] == pytest.approx(5.0, rel=1e-9)
    assert kept["z10"]["margin_kept_mhz"] == pytest.approx(20.0, rel=1e-9)
    for r in result.margins:
        # the plan's distance to the limit is at least the margin asked
        assert r["limit_mhz"] - r["deviation_mhz"] >= r["margin_kept_mhz"] - 1e-9
        assert r["margin_mhz"] == pytest.approx(r["limit_mhz"] - r["margin_kept_mhz"]
                                                - r["deviation_mhz"], abs=1e-9)  # fmt: skip
    assert result.least_margin_mhz == pytest.approx(min(r["margin_mhz"] for r in result.margins))
    assert result.least_margin_mhz >= -1e-9
    # the plan, screened with the case's margins, is safe on every row
    planned = planned_case(case, result)
    assert screen(planned).safe
    free = optimize(case_from_dict(fleet_with_options()), remedies=False)
    assert free.objective > result.objective * (1 + 1e-3)
    # z10's own margin binds: at the case's 45 mHz on both rows the optimum is more
    assert enumerated_optimum(case, np.array([45e-3, 45e-3])) > best * (1 + 1e-3)
    assert min(kept["z10"]["margin_mhz"], kept["z05"]["margin_mhz"]) < 1e-3 * LIMIT_MHZ


def planned_case(case, result):
    """The case with every job at its planned schedule and size (the deferred left out)."""
    jobs = []
    for job, row in zip(case.jobs, result.plan.itertuples(index=False), strict=True):
        if row.n_gpu == 0:
            continue
        jobs.append(
            job.model_copy(
                update={
                    "gpus": int(row.n_gpu),
                    "iteration_period_s": float(row.iteration_period_s),
                    "duty": float(row.duty),
                    "schedule": None,
                    "min_gpus": None,
                }
            )
        )
    return case.model_copy(update={"jobs": jobs})


def test_uniform_margin_plan_matches_the_enumeration_and_the_cli(tmp_path):
    """--margin-share 0.2 on optimize: the plan of the enumeration at 40 mHz on both rows, the
    JSON's margins 10 mHz kept on each."""
    data = fleet_with_options()
    best = enumerated_optimum(case_from_dict(data), np.array([40e-3, 40e-3]))
    out = runner.invoke(
        app, ["optimize", write(tmp_path, data), "-f", "json", "--margin-share", "0.2"]
    )
    assert out.exit_code == 0, out.output
    res = json.loads(out.stdout)
    slack = sum(j.get("priority", 1.0) for j in data["jobs"])
    assert best - slack - 1e-6 <= res["objective"] <= best * (1 + 1e-7)
    for r in res["margins"]:
        assert r["margin_kept_mhz"] == pytest.approx(10.0, rel=1e-9)
        assert r["limit_mhz"] - r["deviation_mhz"] >= 10.0 - 1e-9


# ---- item 3: the validation block ------------------------------------------------------------
def study_result(rows: list[dict], swing_w: dict):
    """A validation study's result as :func:`advisor.network.validate.validation` returns it,
    with the summary rows given (the lines and curves are not read by the block)."""
    import pandas as pd

    from advisor.network.validate import SUMMARY_COLUMNS, Validation

    full = [
        {"bus": 12, "two_area_mhz": float("nan"), "two_area_ratio": float("nan"), **r,
         "ratio": r["simulated_mhz"] / r["network_mhz"] if r["network_mhz"] else float("nan")}
        for r in rows
    ]  # fmt: skip
    summary = pd.DataFrame(full)[SUMMARY_COLUMNS]
    return Validation(pd.DataFrame(), summary, swing_w, {}, pd.DataFrame(), "study")


def test_validation_block_is_each_outputs_worst_error():
    """Errors by hand: |10 - 9.7| / 10 = 3 %, |5 - 5.2| / 5 = 4 % at new_england (job b's
    80 MW swing); 1 % at bus 16; an output with no response carries none."""
    from advisor.network.validate import validation_block

    rows = [
        {"job": "a", "iteration_period_s": 2.0, "output": "new_england",
         "simulated_mhz": 10.0, "network_mhz": 9.7},
        {"job": "b", "iteration_period_s": 3.0, "output": "new_england",
         "simulated_mhz": 5.0, "network_mhz": 5.2},
        {"job": "a", "iteration_period_s": 2.0, "output": "bus 16",
         "simulated_mhz": 2.0, "network_mhz": 2.02},
        {"job": "a", "iteration_period_s": 2.0, "output": "quiet",
         "simulated_mhz": 0.0, "network_mhz": 0.0},
    ]  # fmt: skip
    block = validation_block(study_result(rows, {"a": 60e6, "b": 80e6}), "by hand")
    by = {o["output"]: o for o in block["outputs"]}
    assert set(by) == {"new_england", "bus 16"}
    assert by["new_england"]["error_share"] == pytest.approx(0.04, rel=1e-12)
    assert by["new_england"]["amplitude_mw"] == pytest.approx(80.0, rel=1e-12)
    assert by["bus 16"]["error_share"] == pytest.approx(0.01, rel=1e-12)
    assert block["source"] == "by hand"


def test_validation_block_round_trips_and_raises_a_smaller_margin(tmp_path):
    """Written into the case file, read back, applied: the 4 % error at new_england is 2 mHz of
    the 50 mHz limit, above the 0.5 mHz (1 %) asked, so the margin is raised, with a note; the
    fleet at 47.5-49 mHz (eq. 5) is then unsafe, safe without the block."""
    import yaml

    from advisor.cli import _write_validated_case
    from advisor.network.validate import validation_block

    rows = [{"job": "a", "iteration_period_s": 2.0, "output": "new_england",
             "simulated_mhz": 5.0, "network_mhz": 5.2}]  # fmt: skip
    block = validation_block(study_result(rows, {"a": 80e6}))
    data, expected = sized(two_area(planning_margin_share=0.01), 48.5)
    assert 48.0 < expected < 49.5
    source = write(tmp_path, data)
    target = tmp_path / "validated.yaml"
    _write_validated_case(source, str(target), block)
    written = yaml.safe_load(target.read_text())
    assert written["validation"] == block
    assert written["jobs"] == data["jobs"]
    before = screen(case_from_dict(data))
    assert before.safe
    result = screen(str(target))
    for mode in ("z05", "z10"):
        assert fleet_row(result, mode)["margin_kept_mhz"] == pytest.approx(2.0, rel=1e-12)
    assert fleet_row(result, "z05")["verdict"] == "unsafe"
    assert len(result.notes) == 2
    assert all("raised from 0.500 to 2.000 mHz" in n for n in result.notes)
    assert result.to_dict()["notes"] == list(result.notes)
    out = runner.invoke(app, ["screen", str(target)], env={"COLUMNS": "200"})
    assert "raised from 0.500 to 2.000 mHz" in out.stdout
    # a larger margin asked stands, with no note; --margin-share below the error is raised too
    more = screen(with_margin_share(case_from_dict(written), 0.1))
    assert fleet_row(more, "z05")["margin_kept_mhz"] == pytest.approx(5.0, rel=1e-12)
    assert more.notes == ()
    less = screen(with_margin_share(case_from_dict(written), 0.0))
    assert fleet_row(less, "z05")["margin_kept_mhz"] == pytest.approx(2.0, rel=1e-12)


def test_validation_per_mode_and_unmatched_outputs():
    """An entry naming a mode raises that mode only; an output not screened is named in a note."""
    data = two_area()
    data["validation"] = {
        "outputs": [
            {"output": "new_england", "mode": "z10", "error_share": 0.06, "amplitude_mw": 100},
            {"output": "bus 99", "error_share": 0.02, "amplitude_mw": 100},
        ]
    }
    result = screen(case_from_dict(data))
    assert fleet_row(result, "z05")["margin_kept_mhz"] == 0.0
    assert fleet_row(result, "z10")["margin_kept_mhz"] == pytest.approx(3.0, rel=1e-12)
    assert any("bus 99" in n and "not screened" in n for n in result.notes)


@pytest.mark.parametrize(
    ("entry", "field"),
    [
        ({"error_share": 1.2, "amplitude_mw": 10}, "validation.outputs[0].error_share"),
        ({"error_share": 0.1, "amplitude_mw": 0}, "validation.outputs[0].amplitude_mw"),
        ({"error_share": 0.1}, "validation.outputs[0].amplitude_mw"),
        ({"error_share": 0.1, "amplitude_mw": 10, "note": 1}, "validation.outputs[0].note"),
    ],
)
def test_bad_validation_block(entry, field):
    data = {**two_area(), "validation": {"outputs": [{"output": "new_england", **entry}]}}
    with pytest.raises(CaseError, match=field.replace("[", r"\[").replace("]", r"\]")):
        case_from_dict(data, "case.yaml")


def test_optimize_plans_within_the_validated_margin(tmp_path):
    """The plan of a case whose validation raises the margin to 20 % keeps 10 mHz on each row
    and says so; the enumeration at 40 mHz bounds it."""
    from advisor import optimize

    data = fleet_with_options()
    data["validation"] = {
        "outputs": [{"output": "new_england", "error_share": 0.2, "amplitude_mw": 100}]
    }
    case = case_from_dict(data)
    best = enumerated_optimum(case, np.array([40e-3, 40e-3]))
    result = optimize(case, remedies=False)
    slack = sum(j.priority for j in case.jobs)
    assert best - slack - 1e-6 <= result.objective <= best * (1 + 1e-7)
    assert all(r["margin_kept_mhz"] == pytest.approx(10.0) for r in result.margins)
    assert any("raised from 0.000 to 10.000 mHz" in n for n in result.notes)


@pytest.mark.slow  # an ANDES validation study (one period, about 40 s): in CI's second step
def test_validate_writes_the_block_and_the_network_screen_applies_it(tmp_path):
    """``advisor validate --write-case`` on the packaged IEEE 39-bus network case: the block
    holds, per output, |simulated - network| / simulated of the study's own summary and the
    job's 100 MW swing; the network screen of the written case keeps that share of the limit
    at each output, with a note."""
    pytest.importorskip("andes")
    from pathlib import Path

    import yaml

    case = str(Path(__file__).resolve().parents[1] / "cases" / "ieee39-network.yaml")
    target = tmp_path / "validated.yaml"
    out = runner.invoke(
        app,
        ["validate", case, "--job", "frontier", "--periods", "2.0", "-f", "json",
         "--duration", "45", "--settle", "25", "--harmonics", "3",
         "--write-case", str(target)],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    study = json.loads(out.stdout)
    block = yaml.safe_load(target.read_text())["validation"]
    by = {o["output"]: o for o in block["outputs"]}
    for row in study["summary"]:
        sim, net = row["simulated_mhz"], row["network_mhz"]
        assert by[row["output"]]["error_share"] == pytest.approx(abs(sim - net) / sim, rel=1e-9)
        assert by[row["output"]]["amplitude_mw"] == pytest.approx(
            study["jobs"]["frontier"]["swing_w"] / 1e6, rel=1e-12
        )
    screened = runner.invoke(app, ["screen", str(target), "-f", "json"])
    assert screened.exit_code == 0, screened.output
    got = json.loads(screened.stdout)
    for row in got["fleet"]:
        assert row["margin_kept_mhz"] == pytest.approx(
            by[row["area"]]["error_share"] * got["max_deviation_mhz"], rel=1e-9
        )
    assert len(got["notes"]) == len(by)
    bad = runner.invoke(
        app, ["validate", case, "--job", "frontier", "--periods", "2", "--write-case",
              str(tmp_path / "no" / "such.yaml")],
    )  # fmt: skip
    assert bad.exit_code == 2
    assert "--write-case" in bad.stderr or "no such folder" in bad.stderr


def test_sweep_verdicts_use_each_rows_planning_limit():
    """Per scenario, the sweep's worst row is the screen's row of least margin left, against
    that row's planning limit (the screen of the case at that scenario is the reference)."""
    from advisor.scenarios import monte_carlo
    from advisor.sweep import sweep_screen

    data, _ = sized(two_area(planning_margin_share=0.1), 44.0)
    data["modes"][1]["planning_margin_mhz"] = 15.0
    case = case_from_dict(data)
    table = monte_carlo(case, 12, seed=3, damping_sigma=0.3, frequency_sigma=0.05)
    result = sweep_screen(case, table)
    verdicts = set()
    for s, hour in enumerate(table.hours):
        ref = screen(table.case_at(case, s)).fleet
        worst = ref.loc[ref["margin_mhz"].idxmin()]
        got = result.fleet[result.fleet["hour"] == hour].iloc[0]
        assert got["mode"] == worst["mode"]
        assert got["margin_mhz"] == pytest.approx(worst["margin_mhz"], rel=1e-9, abs=1e-9)
        assert got["verdict"] == worst["verdict"]
        verdicts.add(got["verdict"])
    assert verdicts == {"safe", "unsafe"}, "the draws should put some hours on each side"


def test_report_states_the_margin_kept(tmp_path):
    """The compliance report: the margin in words, a column of it, and the plan's binding row
    with the margin it keeps rather than the advice to ask for one."""
    from advisor.report import report

    data = fleet_with_options(planning_margin_share=0.1)
    data["modes"][1]["planning_margin_mhz"] = 20.0  # binds the plan (the enumeration test)
    out = report(case_from_dict(data, "margin.yaml"), tmp_path / "r", plan=True)
    page = (out / "report.html").read_text()
    assert "Planning margin kept below the limit: 5-20 mHz" in page
    assert "planning margin kept [mHz]" in page
    assert "must be asked of the limit" not in page
    assert "keeps 20.000 mHz of planning margin below the limit on its binding row" in page
    got = json.loads((out / "report.json").read_text())["optimize"]["margins"]
    assert {r["mode"]: r["margin_kept_mhz"] for r in got} == pytest.approx({"z05": 5, "z10": 20})


# ---- item 4 (issue item 5): the error grows with the site's swing ----------------------------
def entry(output: str, share: float, mw: float) -> dict:
    return {"output": output, "error_share": share, "amplitude_mw": mw}


def test_error_at_the_largest_site_swing():
    """2 % at 100 MW and 6 % at 300 MW. A site swinging N (700 - 100) / 0.9 W: 75 000 GPUs are
    50 MW (2 %), 300 000 are 200 MW (6 %: the next amplitude validated above), 600 000 are
    400 MW (6 % + 2 % per 100 MW beyond 300 MW = 8 %, extrapolated); two jobs at one site add
    their swings (2 x 150 000 GPUs: 200 MW)."""
    data = two_area()
    data["validation"] = {
        "outputs": [entry("new_england", 0.02, 100.0), entry("new_england", 0.06, 300.0)]
    }
    for gpus, share, word in [
        ([75_000], 0.02, "validated at 100 MW"),
        ([300_000], 0.06, "validated at 300 MW"),
        ([600_000], 0.08, "extrapolated to the largest site swing 400 MW"),
        ([150_000, 150_000], 0.06, "validated at 300 MW"),
    ]:
        case = dict(data)
        case["jobs"] = [{**data["jobs"][0], "name": f"j{i}", "gpus": n} for i, n in enumerate(gpus)]
        result = screen(case_from_dict(case))
        for mode in ("z05", "z10"):
            kept = fleet_row(result, mode)["margin_kept_mhz"]
            assert kept == pytest.approx(share * LIMIT_MHZ, rel=1e-9), (gpus, mode)
        assert all(word in n for n in result.notes), (gpus, result.notes)


def test_write_case_keeps_studies_at_other_swings(tmp_path):
    """A second --write-case at another amplitude adds to the block; at the same one, replaces."""
    import yaml

    from advisor.cli import _write_validated_case

    source = write(tmp_path, two_area())
    target = str(tmp_path / "v.yaml")
    _write_validated_case(source, target, {"outputs": [entry("new_england", 0.02, 100.0)]})
    _write_validated_case(target, target, {"outputs": [entry("new_england", 0.06, 300.0)]})
    got = yaml.safe_load((tmp_path / "v.yaml").read_text())["validation"]["outputs"]
    assert sorted((e["amplitude_mw"], e["error_share"]) for e in got) == [(100, 0.02), (300, 0.06)]
    _write_validated_case(target, target, {"outputs": [entry("new_england", 0.05, 300.0)]})
    got = yaml.safe_load((tmp_path / "v.yaml").read_text())["validation"]["outputs"]
    assert sorted((e["amplitude_mw"], e["error_share"]) for e in got) == [(100, 0.02), (300, 0.05)]


@pytest.mark.slow  # three ANDES validation studies (one period each, about 40 s apiece)
def test_swing_margin_against_validate_at_two_amplitudes(tmp_path):
    """``advisor validate --write-case`` at 100 MW and then 300 MW of swing at bus 12 (150 000
    and 450 000 GPUs) leaves both studies in the block; a case whose largest site swings
    200 MW then keeps, at every output of the network screen, at least the share of the limit
    by which ANDES's simulation at 200 MW exceeds the network response there."""
    pytest.importorskip("andes")
    from pathlib import Path

    import yaml

    base = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "cases" / "ieee39-network.yaml").read_text()
    )
    quick = ["--job", "frontier", "--periods", "2.0", "-f", "json", "--duration", "45",
             "--settle", "25", "--harmonics", "3"]  # fmt: skip

    def at(gpus: int, data: dict) -> dict:
        out = copy.deepcopy(data)
        for job in out["jobs"]:
            if job["name"] == "frontier":
                job["gpus"] = gpus
        return out

    target = tmp_path / "validated.yaml"
    for gpus, name in [(150_000, "a.yaml"), (450_000, "b.yaml")]:
        data = at(gpus, yaml.safe_load(target.read_text()) if target.exists() else base)
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data))
        res = runner.invoke(app, ["validate", str(path), *quick, "--write-case", str(target)])
        assert res.exit_code == 0, res.output
    block = yaml.safe_load(target.read_text())["validation"]["outputs"]
    amps = {}
    for e in block:
        amps.setdefault(e["output"], set()).add(e["amplitude_mw"])
    assert all(a == {100.0, 300.0} for a in amps.values())

    middle = tmp_path / "middle.yaml"
    middle.write_text(yaml.safe_dump(at(300_000, yaml.safe_load(target.read_text()))))
    res = runner.invoke(app, ["validate", str(middle), *quick])
    assert res.exit_code == 0, res.output
    study = json.loads(res.stdout)
    assert study["jobs"]["frontier"]["swing_w"] == pytest.approx(200e6, rel=1e-12)
    screened = json.loads(runner.invoke(app, ["screen", str(middle), "-f", "json"]).stdout)
    kept = {r["area"]: r["margin_kept_mhz"] for r in screened["fleet"]}
    limit = screened["max_deviation_mhz"]
    for row in study["summary"]:
        sim, net = row["simulated_mhz"], row["network_mhz"]
        needed = max(0.0, (sim - net) / sim) * limit  # at the limit, the model's shortfall
        assert kept[row["output"]] >= needed, row["output"]
