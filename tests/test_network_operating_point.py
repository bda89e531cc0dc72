"""The network linearised about the case's operating point (issue 13, ``advisor[network]``).

A campus draws its mean power all the while its square wave swings about it. The network's
response is linearised about the case with every site's mean draw added at its bus as a
constant-power load, :math:`N (d P_\\mathrm{TDP} + (1 - d) P_\\mathrm{idle}) / \\eta` (unity power
factor), and ANDES's time-domain simulation with the mean load in the case is the independent
reference. Measured here (ANDES 2.0, IEEE 39, bus 21, T = 3 s, d = 0.8, 25 MW swing about a
121 MW mean at the bus, 45 s simulated): the loaded linearisation within 1.1 % of the
simulation on every line (0.990-1.003); the case as shipped 9-17 % above it on the fundamental
at every output and up to 9.9 % under the line rule (the centre of inertia of bus 39; 2.5-2.9 %
at bus 12 and the New England group, -0.2 % at bus 21, whose second harmonic dominates and
barely moves).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("andes")  # installed with the extra, as CI does

from advisor.case import case_from_dict
from advisor.criterion import rule_deviation_per_gpu_hz
from advisor.forcing import harmonic_amplitude_w
from advisor.network import frequency_response, load_network
from advisor.network.lines import case_network, network_study, site_loads_w

pytestmark = pytest.mark.network
CASE = "ieee39/ieee39_full.xlsx"

#: A 150 000-GPU campus and a 37 500-GPU job beside it at bus 21 (274 MW of case load there):
#: the job's swing is 37 500 x 600 / 0.9 W = 25 MW; the bus's mean draw
#: (150 000 + 37 500) x (0.8 x 700 + 0.2 x 100) / 0.9 W = 120.8 MW.
LOADED = {
    "name": "bus 21 with a campus",
    "max_deviation_mhz": 50,
    "rule": "line",
    "harmonics": 3,
    "areas": {
        "buses_30_31_32_33_34_35_36_37_38": {"kinetic_energy_gws": 30.74},
        "buses_39": {"kinetic_energy_gws": 59.95},
    },
    "modes": [
        {
            "name": "inter-area",
            "frequency_hz": 0.641,
            "damping_ratio": 0.185,
            "between": [["buses_30_31_32_33_34_35_36_37_38"], ["buses_39"]],
        }
    ],
    "grid": {"model": "network", "case": CASE, "observe_buses": [21, 12]},
    "sites": {"bus21": {"area": "buses_30_31_32_33_34_35_36_37_38", "efficiency": 0.9, "bus": 21}},
    "jobs": [
        {"name": "campus", "site": "bus21", "gpus": 150_000, "iteration_period_s": 2.5,
         "duty": 0.8},
        {"name": "probe", "site": "bus21", "gpus": 37_500, "iteration_period_s": 3.0,
         "duty": 0.8},
    ],
}  # fmt: skip
MEAN_W = 187_500 * (0.8 * 700 + 0.2 * 100) / 0.9
SWING_W = 37_500 * 600 / 0.9


def test_site_loads_are_the_jobs_mean_draw():
    # N (d TDP + (1 - d) idle) / eta per job, jobs at one bus added
    loads = site_loads_w(case_from_dict(LOADED))
    assert loads == {21: pytest.approx(MEAN_W, rel=1e-12)}
    assert abs(SWING_W - 25e6) < 1e-3  # W


def test_operating_point_is_cached_and_recorded():
    case = case_from_dict(LOADED)
    model = case_network(case)
    assert case_network(case) is model  # one load per process and operating point
    assert load_network(CASE, loads_w={21: MEAN_W}) is model  # the same key: file and loads
    shipped = load_network(CASE)
    assert shipped is not model
    op, base = model.operating_point, shipped.operating_point
    assert op["added_loads_mw"] == {"21": pytest.approx(MEAN_W / 1e6, abs=1e-6)}
    assert op["load_mw"] == pytest.approx(base["load_mw"] + MEAN_W / 1e6, rel=1e-9)
    # the power flow carried it: generation grew by the load and its extra losses
    assert op["generation_mw"] - base["generation_mw"] == pytest.approx(MEAN_W / 1e6, rel=0.1)
    assert op["power_flow_converged"]
    # and the network study, hence the screen's and the optimiser's JSON, names it
    study = network_study(case)
    assert study.grid.provenance["operating_point"]["added_loads_mw"] == op["added_loads_mw"]
    assert study.grid.provenance["sha256"] == shipped.sha256


def test_unknown_site_bus_names_the_site(tmp_path):
    from advisor.errors import CaseError

    data = {**LOADED, "sites": {"bus21": {**LOADED["sites"]["bus21"], "bus": 999}}}
    with pytest.raises(CaseError, match=r"sites\.bus21\.bus: no such bus.*999"):
        case_network(case_from_dict(data))


@pytest.mark.slow  # an ANDES simulation, 12 s: in CI's second step
def test_simulation_with_the_mean_load_agrees_with_the_loaded_linearisation():
    # issue 13's acceptance: ANDES simulation of a 25 MW square wave (d = 0.8, T = 3 s) at
    # bus 21, the bus carrying a 121 MW mean draw, against the network response linearised
    # about that operating point: within 3 % on every output under the case's rule and on
    # every line of at least a tenth of its output's strongest (measured 0.990-1.003). The case
    # as shipped (no mean draw) misses by more: measured up to 9.9 % high under the rule and
    # 9.2-17 % on the fundamental
    from advisor.network.validate import validation

    case = case_from_dict(LOADED)
    result = validation(case, ["probe"], [3.0], duration_s=45.0, settle_s=25.0)
    summary, lines = result.summary, result.lines
    assert set(summary["output"]) == {
        "bus 21", "bus 12", "area buses_30_31_32_33_34_35_36_37_38", "area buses_39"
    }  # fmt: skip
    assert summary["ratio"].to_numpy() == pytest.approx(1.0, abs=0.03)
    strong = lines[lines["strong"]]
    assert len(strong) >= 8
    assert strong["ratio"].to_numpy() == pytest.approx(1.0, abs=0.03)
    assert result.provenance["operating_point"]["added_loads_mw"] == {
        "21": pytest.approx(MEAN_W / 1e6, abs=1e-6)
    }
    # the same simulated lines against the unloaded linearisation (direct sparse solves)
    shipped = load_network(CASE)
    machine_bus = shipped.machine_bus
    groups = [np.flatnonzero(machine_bus != 39), np.flatnonzero(machine_bus == 39)]
    n = np.sort(lines["harmonic"].unique())
    hb, ha = frequency_response(shipped, 21, n / 3.0, [21, 12], dict(enumerate(groups)))
    unloaded = np.abs(np.hstack([hb, ha])) * harmonic_amplitude_w(n, 0.8, SWING_W)[:, None]
    order = ["bus 21", "bus 12", "area buses_30_31_32_33_34_35_36_37_38", "area buses_39"]
    sim = np.stack(
        [lines[lines["output"] == o].sort_values("harmonic")["simulated_mhz"] for o in order], 1
    )  # (N, Q) [mHz]
    rule_bias = rule_deviation_per_gpu_hz(unloaded.T * 1e3, "line") / rule_deviation_per_gpu_hz(
        sim.T, "line"
    )
    fundamental_bias = unloaded[0] * 1e3 / sim[0]
    assert rule_bias.max() > 1.06  # well outside the 3 % the loaded linearisation meets
    assert fundamental_bias.min() > 1.06  # conservative on every output's fundamental ...
    assert fundamental_bias.max() > 1.12  # ... by more than 12 % somewhere


REPORT = Path(__file__).resolve().parents[1] / "reports" / "ieee39-network-bus21"


def test_committed_25_mw_study_is_within_3_percent():
    # issue 13's goal on the committed study (reports/validate-network.sh, not run here): a
    # 25 MW wave at bus 21 beside a 150 000-GPU campus, T_iter 1-10 s, ANDES with the 121 MW
    # mean in the case against the network at that operating point: within 3 % on every output
    # under the case's rule at every period (measured 0.990-1.007). Per line it is within
    # 0.917-1.015: the low one is the second harmonic at bus 12 for T = 1.5 s (1.33 Hz), on the
    # steep flank of a zero of that response (-25 % per 0.03 Hz), where the trapezoid rule's
    # frequency warping at 1/32 s (0.6 % at 1.33 Hz) moves it by several per cent.
    import json

    import pandas as pd

    summary = pd.read_csv(REPORT / "summary.csv")
    lines = pd.read_csv(REPORT / "lines.csv")
    periods = np.sort(summary["iteration_period_s"].unique())
    assert periods[0] <= 1.0
    assert periods[-1] >= 10.0
    assert periods.size >= 10
    assert set(summary["output"]) == {
        "bus 21", "bus 12", "bus 16", "area buses_30_31_32_33_34_35_36_37_38", "area buses_39"
    }  # fmt: skip
    assert summary["ratio"].to_numpy() == pytest.approx(1.0, abs=0.03)
    strong = lines[lines["strong"]]
    assert strong["ratio"].to_numpy() == pytest.approx(1.0, abs=0.10)
    recorded = json.loads((REPORT / "validation.json").read_text())["network"]
    assert recorded["operating_point"]["added_loads_mw"] == {
        "21": pytest.approx(MEAN_W / 1e6, abs=1e-6)
    }
    # the table is current: its network column is today's response at that operating point
    model = load_network(CASE, loads_w={21: MEAN_W})
    groups = {
        "ne": np.flatnonzero(model.machine_bus != 39),
        "ny": np.flatnonzero(model.machine_bus == 39),
    }
    order = ["bus 21", "bus 12", "bus 16", "area buses_30_31_32_33_34_35_36_37_38",
             "area buses_39"]  # fmt: skip
    for period, g in lines.groupby("iteration_period_s"):
        n = np.sort(g["harmonic"].unique())
        hb, ha = frequency_response(model, 21, n / period, [21, 12, 16], groups)
        want = np.abs(np.hstack([hb, ha])) * harmonic_amplitude_w(n, 0.8, SWING_W)[:, None]
        got = g.set_index(["output", "harmonic"])["network_mhz"]
        for q, out in enumerate(order):
            for i, k in enumerate(n):
                assert got[(out, k)] == pytest.approx(want[i, q] * 1e3, rel=1e-6, abs=1e-12)
