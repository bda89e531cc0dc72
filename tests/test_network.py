"""The network model (optional extra ``advisor[network]``, on ANDES): modes and response.

References: ``../shared/notes/andes.md`` (facts measured here on ANDES 2.0 and the IEEE 39-bus
dynamic case ``ieee39/ieee39_full.xlsx``): the inter-area mode at 0.639 Hz and 18.8 % damping by
ANDES's own EIG, 0.641 Hz and 18.5 % from the linearised DAE pencil; the machine at bus 39
against the other nine; kinetic energies 59.95 GW s at bus 39 and 30.74 GW s for the rest
(M = 2H on each machine's rating); with the load at bus 36 the two-area formula and the network
agree at resonance, at bus 12 the network's coupling is about a third of the formula's.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

pytest.importorskip("andes")  # installed with the extra, as CI does

from advisor import screen
from advisor.case import load_case, packaged_cases
from advisor.cli import app
from advisor.errors import CaseError
from advisor.grid import frequency_gain_hz_per_w
from advisor.network import (
    electromechanical_modes,
    frequency_response,
    load_network,
)

pytestmark = pytest.mark.network
CASE = "ieee39/ieee39_full.xlsx"
runner = CliRunner()


@pytest.fixture(scope="module")
def model():
    return load_network(CASE)


@pytest.fixture(scope="module")
def modes(model):
    return electromechanical_modes(model)


def test_machine_energies_on_their_own_ratings(model):
    assert len(model.machine_names) == 10
    bus39 = list(model.machine_bus).index(39)
    assert model.machine_energy_j[bus39] / 1e9 == pytest.approx(59.95, rel=1e-9)
    rest = np.delete(model.machine_energy_j, bus39).sum() / 1e9
    assert rest == pytest.approx(30.74, abs=0.005)


def test_the_inter_area_mode_and_its_groups(model, modes):
    inter = [m for m in modes if m.kind == "inter-area"]
    assert len(inter) == 1
    mode = inter[0]
    assert mode.frequency_hz == pytest.approx(0.639, abs=0.003)  # ANDES EIG 0.639, pencil 0.641
    assert mode.damping_ratio == pytest.approx(0.188, abs=0.005)  # 18.8 % / 18.5 %
    one, two = (set(model.machine_bus[g].tolist()) for g in mode.groups)
    assert one == set(range(30, 39))
    assert two == {39}
    assert mode.group_energy_j[0] / 1e9 == pytest.approx(30.74, abs=0.005)
    # the local modes: ten machines give nine electromechanical modes, all between 0.9-1.7 Hz
    assert len(modes) == 9
    assert all(0.9 < m.frequency_hz < 1.7 for m in modes if m.kind == "local")


def _two_area_hz_per_w(mode, f_hz, fs=60.0):
    b = mode.participation_b
    return frequency_gain_hz_per_w(
        f_hz, mode.frequency_hz, mode.damping_ratio, mode.equivalent_energy_j, b, b, fs
    )


def test_network_response_against_the_two_area_formula(model, modes):
    mode = next(m for m in modes if m.kind == "inter-area")
    ne = {"new_england": np.flatnonzero(model.machine_bus != 39)}
    f = np.array([mode.frequency_hz])
    # bus 36 (generator bus of the swinging group): the reduction holds at resonance
    _, at36 = frequency_response(model, 36, f, areas=ne)
    assert abs(at36[0, 0]) == pytest.approx(_two_area_hz_per_w(mode, f[0]), rel=0.05)
    # bus 12 couples weakly to the mode: about a third of the formula (3.8 of 10.9 mHz for a
    # 24.9 MW line)
    bus_hz, at12 = frequency_response(model, 12, f, observe_buses=[12], areas=ne)
    ratio = abs(at12[0, 0]) / _two_area_hz_per_w(mode, f[0])
    assert 0.25 < ratio < 0.45
    assert abs(at12[0, 0]) * 24.9e6 * 1e3 == pytest.approx(3.8, abs=0.3)
    # the bus's own frequency swings more than its area's centre of inertia
    assert abs(bus_hz[0, 0]) > abs(at12[0, 0])


def test_response_is_vectorised_over_frequencies(model):
    f = np.array([0.1, 0.3, 0.641, 1.0])
    one_by_one = np.concatenate(
        [frequency_response(model, 12, [x], observe_buses=[12, 39])[0] for x in f]
    )
    together, _ = frequency_response(model, 12, f, observe_buses=[12, 39])
    assert together == pytest.approx(one_by_one, rel=1e-12)


def test_write_case_from_the_network(tmp_path, model):
    text = packaged_cases()["ieee39"].read_text(encoding="utf-8")
    data = yaml.safe_load(text)
    data["sites"]["bus12"]["bus"] = 12
    template = tmp_path / "template.yaml"
    template.write_text(yaml.safe_dump(data))
    out = tmp_path / "network.yaml"
    res = runner.invoke(app, ["modes", CASE, "--write-case", str(out), "--template", str(template)])
    assert res.exit_code == 0, res.output
    case = load_case(out)
    model_file = Path(__import__("andes").get_case(CASE))
    assert case.provenance["sha256"] == hashlib.sha256(model_file.read_bytes()).hexdigest()
    (mode,) = case.modes
    assert mode.frequency_hz == pytest.approx(0.641, abs=0.002)
    # bus 12 swings with the New England machines
    assert case.sites["bus12"].area == mode.between[0][0]
    # the reduction of the written case is the network's: B = 59.95 / 90.69
    energies = {a: v.kinetic_energy_gws for a, v in case.areas.items()}
    assert energies[mode.between[1][0]] == pytest.approx(59.95)
    row = screen(case).jobs.iloc[0]
    # eq. (5) on resonance with the network's ζ = 0.185: far below the paper's 74.8 mHz at 0.03
    assert row["deviation_mhz"] < 15.0
    assert math.isfinite(row["n_star"])


def test_bad_network_cases(tmp_path):
    with pytest.raises(CaseError, match="no such file, and no ANDES case"):
        load_network(tmp_path / "missing.xlsx")
    junk = tmp_path / "junk.xlsx"
    junk.write_bytes(b"not a spreadsheet")
    res = runner.invoke(app, ["modes", str(junk)])
    assert res.exit_code == 2
    assert str(junk) in res.stderr
    assert "Traceback" not in res.stderr


def test_power_flow_that_does_not_converge(tmp_path):
    import andes

    heavy = tmp_path / "heavy.xlsx"
    with warnings.catch_warnings():  # ANDES's own pandas deprecations
        warnings.simplefilter("ignore")
        ss = andes.load(andes.get_case(CASE), setup=False, no_output=True, default_config=True)
        ss.PQ.p0.v[:] = [5 * x for x in ss.PQ.p0.v]  # five times the load
        andes.io.xlsx.write(ss, str(heavy), overwrite=True)
    res = runner.invoke(app, ["modes", str(heavy)])
    assert res.exit_code == 2
    assert "power flow: did not converge" in res.stderr
    assert res.stdout == ""


def test_modal_response_matches_direct_solves(model):
    # partial fractions over the pencil's modes, with the network's algebraic feedthrough,
    # against one sparse solve per frequency at frequencies the build did not check
    from advisor.network import modal_response
    from advisor.network.modes import eigen

    eig = eigen(model)
    ne = {"new_england": np.flatnonzero(model.machine_bus != 39)}
    f = np.geomspace(0.05, 8.0, 11)
    for bus in (12, 36):
        resp = modal_response(model, bus, [bus, 39], ne, eig=eig)
        assert resp.check_error < 1e-8
        direct = np.hstack(frequency_response(model, bus, f, [bus, 39], ne))
        assert resp(f) == pytest.approx(direct, rel=1e-8)


NETWORK_CASE = {
    "name": "IEEE 39-bus on its ANDES dynamic model",
    "max_deviation_mhz": 50,
    "rule": "line",
    "harmonics": 10,
    "areas": {
        "new_england": {"kinetic_energy_gws": 30.74},
        "new_york": {"kinetic_energy_gws": 59.95},
    },
    "modes": [
        {
            "name": "inter-area",
            "frequency_hz": 0.641,
            "damping_ratio": 0.185,
            "between": [["new_england"], ["new_york"]],
        }
    ],
    "observe": ["new_england"],
    "grid": {"model": "network", "case": CASE, "observe_buses": [12, 36]},
    "sites": {
        "bus12": {"area": "new_england", "efficiency": 0.9, "bus": 12},
        "bus36": {"area": "new_england", "efficiency": 0.9, "bus": 36},
    },
    "jobs": [
        {
            "name": "frontier",
            "site": "bus12",
            "gpus": 1_000_000,
            "iteration_period_s": 1.559,
            "duty": 0.8,
        },
        {
            "name": "second",
            "site": "bus36",
            "gpus": 100_000,
            "iteration_period_s": 2.5,
            "duty": 0.8,
        },
    ],
}


@pytest.fixture(scope="module")
def network_result(model):
    from advisor.case import case_from_dict
    from advisor.network.screen import network_screen

    return network_screen(case_from_dict(NETWORK_CASE), model=model)


def _deviation_direct_hz(model, bus, period_s, duty, n_gpu, observe, areas):
    """The line rule from direct sparse solves: max_n N |H(n/T)| a_n."""
    from advisor.forcing import harmonic_amplitude_w, swing_per_gpu_w

    n = np.arange(1, 11)
    a = harmonic_amplitude_w(n, duty, swing_per_gpu_w(700.0, 100.0, 0.9))
    hb, ha = frequency_response(model, bus, n / period_s, observe, areas)
    return n_gpu * (np.abs(np.hstack([hb, ha])) * a[:, None]).max(axis=0)


NINE = "area buses_30_31_32_33_34_35_36_37_38"
BUS39 = "area buses_39"


def _coherent_groups(model) -> dict:
    """The two coherent groups of the IEEE 39 inter-area mode, built by hand from the notes
    (../shared/notes/andes.md: the machine at bus 39 against the nine New England machines),
    as the screen names them."""
    return {
        NINE: np.flatnonzero(model.machine_bus != 39),
        BUS39: np.flatnonzero(model.machine_bus == 39),
    }


def test_network_screen_is_the_networks_response(model, network_result):
    # issue 14: with no observe_groups / observe_machines the centres observed are the two
    # coherent groups of the 0.641 Hz inter-area mode (not ANDES's Bus.area areas, whose area 1
    # holds machines of both groups), checked against direct sparse solves with the groups
    # built by hand
    buses, areas = [12, 36], _coherent_groups(model)
    jobs = network_result.jobs
    for name, bus, period, gpus in (("frontier", 12, 1.559, 1e6), ("second", 36, 2.5, 1e5)):
        got = jobs[jobs["job"] == name]["deviation_mhz"].to_numpy()
        ref = _deviation_direct_hz(model, bus, period, 0.8, gpus, buses, areas) * 1e3
        assert got == pytest.approx(ref, rel=1e-8)
    assert list(network_result.fleet["area"]) == ["bus 12", "bus 36", NINE, BUS39]
    net = network_result.to_dict()["network"]
    assert net["outputs"]["centres"][BUS39] == ["GENROU_10"]
    assert "inter-area" in net["outputs"]["origin"]


def test_observed_machines_and_groups_named_in_the_case(model):
    # issue 14: a case names its own groups (by machine or by bus) and single machines; a
    # machine's output is its speed, f_s * d(omega) (a centre of inertia of one machine)
    from advisor.case import case_from_dict
    from advisor.network.screen import network_screen

    data = yaml.safe_load(yaml.safe_dump(NETWORK_CASE))
    data["grid"]["observe_groups"] = {"south": ["GENROU_3", 33], "ny": [39]}
    data["grid"]["observe_machines"] = ["GENROU_5"]
    result = network_screen(case_from_dict(data), model=model)
    assert list(result.fleet["area"]) == [
        "bus 12", "bus 36", "area south", "area ny", "machine GENROU_5"
    ]  # fmt: skip
    names = list(model.machine_names)
    areas = {
        "south": [names.index("GENROU_3"), int(np.flatnonzero(model.machine_bus == 33)[0])],
        "ny": [names.index("GENROU_10")],
        "g5": [names.index("GENROU_5")],
    }
    jobs = result.jobs
    got = jobs[jobs["job"] == "frontier"]["deviation_mhz"].to_numpy()
    ref = _deviation_direct_hz(model, 12, 1.559, 0.8, 1e6, [12, 36], areas) * 1e3
    assert got == pytest.approx(ref, rel=1e-8)
    # the machine's own speed swings more than the group it belongs to in the default outputs
    default = network_screen(case_from_dict(NETWORK_CASE), model=model).jobs
    nine = default[(default["job"] == "frontier") & (default["area"] == NINE)]
    assert got[-1] > float(nine["deviation_mhz"].iloc[0])


@pytest.mark.parametrize(
    ("field", "value", "where"),
    [
        ("observe_machines", ["GENROU_99"], "grid.observe_machines[0]"),
        ("observe_groups", {"north": ["GENROU_1", "nobody"]}, "grid.observe_groups.north[1]"),
        ("observe_bus_areas", [7], "grid.observe_bus_areas[0]"),
    ],
)
def test_unknown_machine_names_the_field(tmp_path, field, value, where):
    data = yaml.safe_load(yaml.safe_dump(NETWORK_CASE))
    data["grid"][field] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    got = runner.invoke(app, ["screen", str(path)])
    assert got.exit_code == 2
    assert str(path) in got.stderr
    assert where in got.stderr
    assert "no such" in got.stderr or "no area" in got.stderr
    assert "Traceback" not in got.stderr


def test_network_danger_band_edges_sit_on_the_limit(model, network_result):
    buses, areas = [12, 36], _coherent_groups(model)
    rows = network_result.jobs
    row = rows[(rows["job"] == "frontier") & (rows["area"] == "bus 12")].iloc[0]
    assert row["verdict"] == "unsafe"
    assert row["danger_bands"], "a million GPUs on resonance has a band"
    out = list(network_result.jobs[rows["job"] == "frontier"]["area"]).index("bus 12")
    first, last = network_result.scan_periods_s
    inner = [e for band in row["danger_bands"] for e in band if first < e < last]
    assert inner  # edges inside the scan, not only its ends
    for lo, hi in row["danger_bands"]:
        for edge in (lo, hi):
            if first < edge < last:  # not a scan end
                dev = _deviation_direct_hz(model, 12, edge, 0.8, 1e6, buses, areas)[out]
                assert dev * 1e3 == pytest.approx(50.0, rel=1e-5)


def test_network_grid_needs_every_site_bus():
    from advisor.case import case_from_dict

    data = yaml.safe_load(yaml.safe_dump(NETWORK_CASE))
    del data["sites"]["bus36"]["bus"]
    with pytest.raises(CaseError, match="a site needs its bus"):
        case_from_dict(data)


def test_screen_command_uses_the_network(tmp_path):
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(NETWORK_CASE))
    out = runner.invoke(app, ["screen", str(path), "--format", "json"])
    assert out.exit_code == 0, out.output
    import json

    rows = json.loads(out.stdout)["jobs"]
    assert {r["mode"] for r in rows} == {"network"}
    two = json.loads(runner.invoke(app, ["screen", str(path), "-f", "json", "--two-area"]).stdout)
    assert {r["mode"] for r in two["jobs"]} == {"inter-area"}


@pytest.mark.slow  # ANDES simulations, 17 s and more each: in CI's second step
@pytest.mark.parametrize(("bus", "period_s"), [(12, 2.5), (36, 4.0)])
def test_nonlinear_simulation_agrees_with_the_network_response(bus, period_s):
    # issue 5's acceptance test, one period per bus here (the sweep is committed under
    # reports/, checked below): ANDES time-domain simulation of a 100 MW square wave (d = 0.8)
    # at the bus, the steady lines of the bus's frequency and of each area's centre of inertia,
    # against |H| a_n; within 10 % (measured 0.97-1.04 at bus 12, T = 2.5 s)
    from advisor.network.validate import simulate_lines

    df = simulate_lines(CASE, bus, [period_s], 0.8, 100e6, harmonics=3, observe_buses=[bus])
    assert set(df["output"]) == {f"bus {bus}", NINE, BUS39}
    strong = df[df["network_mhz"] > 0.1 * df.groupby("output")["network_mhz"].transform("max")]
    assert len(strong) >= 6
    assert strong["ratio"].to_numpy() == pytest.approx(1.0, abs=0.10)


@pytest.mark.slow  # a validation study of ANDES simulations, 21 s: in CI's second step
def test_validate_command(tmp_path):
    path = tmp_path / "net.yaml"
    data = yaml.safe_load(yaml.safe_dump(NETWORK_CASE))
    data["jobs"][1]["gpus"] = 150_000  # 100 MW at bus 36
    path.write_text(yaml.safe_dump(data))
    bad = runner.invoke(app, ["validate", str(path), "--job", "nobody", "--periods", "2.5"])
    assert bad.exit_code == 2
    assert "no job of that name" in bad.stderr
    out_dir = tmp_path / "out"
    out = runner.invoke(
        app,
        ["validate", str(path), "--job", "second", "--periods", "4.0", "-f", "json",
         "--duration", "45", "--settle", "25", "--harmonics", "3", "--out", str(out_dir)],
    )  # fmt: skip
    assert out.exit_code == 0, out.output
    import json

    got = json.loads(out.stdout)
    assert got["jobs"]["second"]["swing_w"] == pytest.approx(150_000 * 600 / 0.9)
    top = max(got["lines"], key=lambda r: r["network_mhz"])
    assert top["ratio"] == pytest.approx(1.0, abs=0.10)
    # no two-area figure on a group the case's areas are not; the site's bus takes its site's
    # area
    assert got["two_area_area"][BUS39] is None
    assert got["two_area_area"]["bus 36"] == "new_england"
    rows = {r["output"]: r for r in got["summary"]}
    assert rows["bus 36"]["two_area_mhz"] > 0
    assert rows[BUS39]["two_area_mhz"] is None  # NaN in the table, null in JSON
    # the operating point simulated and linearised about: both sites' mean draw
    # N (d TDP + (1 - d) idle) / eta, 1e6 x 580 / 0.9 W at bus 12 and 150 000 x 580 / 0.9 at 36
    added = got["network"]["operating_point"]["added_loads_mw"]
    assert added == pytest.approx({"12": 1e6 * 580 / 0.9 / 1e6, "36": 0.15 * 580 / 0.9})
    assert sorted(p.name for p in out_dir.iterdir()) == [
        "curves.csv", "lines.csv", "summary.csv", "validation.json", "validation.png"
    ]  # fmt: skip
    assert json.loads((out_dir / "validation.json").read_text()) == got


@pytest.mark.parametrize(
    ("args", "field", "message"),
    [
        (["--periods", "2,abc"], "--periods", "not a number"),
        (["--periods", "-1"], "--periods", "positive"),
        (["--periods", "20"], "--periods", "under two periods"),
        (["--periods", "2.5,0.4"], "--periods", "above 2 Hz"),
        (["--periods", "2", "--settle", "70"], "--settle", "must be below --duration"),
    ],
)
def test_validate_refuses_bad_periods_before_simulating(tmp_path, args, field, message):
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(NETWORK_CASE))
    out_dir = tmp_path / "out"
    got = runner.invoke(
        app, ["validate", str(path), "--job", "second", *args, "--out", str(out_dir)]
    )
    assert got.exit_code == 2
    assert field in got.stderr
    assert message in got.stderr
    assert "Traceback" not in got.stderr
    assert not out_dir.exists()  # nothing written


def test_validate_refuses_a_bad_out_folder_before_simulating(tmp_path):
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump(NETWORK_CASE))
    afile = tmp_path / "afile"
    afile.write_text("hello")
    got = runner.invoke(
        app, ["validate", str(path), "--job", "second", "--periods", "4", "--out", str(afile)]
    )
    assert got.exit_code == 2
    assert "is a file" in got.stderr
    assert afile.read_text() == "hello"


def test_on_share_is_the_exact_mean_of_the_wave():
    # the simulated load over each step is the wave's mean over it (validate._on_share):
    # from its running integral, a whole period gives the duty, a window across an edge the
    # share of it before the edge
    from advisor.network.validate import _on_share

    share = _on_share(6.0, 0.8)  # on over [0, 4.8) of every 6 s
    assert share(0.0, 6.0) == pytest.approx(0.8, abs=1e-15)
    assert share(60.0, 120.0) == pytest.approx(0.8, abs=1e-15)
    assert share(4.7, 4.9) == pytest.approx(0.5, abs=1e-12)
    assert share(4.8, 5.9) == pytest.approx(0.0, abs=1e-12)
    assert share(5.9, 6.1) == pytest.approx(0.5, abs=1e-12)
    assert share(1.0, 2.0) == pytest.approx(1.0, abs=1e-12)


VALIDATION = Path(__file__).resolve().parents[1] / "reports"


@pytest.mark.parametrize(
    ("folder", "buses"),
    [("ieee39-network-validation", {12, 16}), ("ieee39-network-held-out", {3, 24})],
)
def test_committed_validation_meets_the_acceptance_bound(folder, buses):
    # issue 5: the network-response screen within 10 % of the nonlinear simulation at every
    # period from 1 to 10 s, at the observed buses and the centres of inertia, loads at two
    # buses (12, 16) and, held out, at two others with other duties and periods
    # (reports/validate-network.sh wrote these tables; ~20 min, not run here)
    import pandas as pd

    summary = pd.read_csv(VALIDATION / folder / "summary.csv")
    lines = pd.read_csv(VALIDATION / folder / "lines.csv")
    assert set(summary["bus"]) == buses
    periods = np.sort(summary["iteration_period_s"].unique())
    assert periods[0] <= 1.1
    assert periods[-1] >= 8.5
    assert periods.size >= 7
    outputs = set(summary["output"])
    assert outputs == {"bus 12", "bus 16", "bus 3", "bus 24", NINE, BUS39}
    assert summary["ratio"].to_numpy() == pytest.approx(1.0, abs=0.10)
    strong = lines[lines["strong"]]
    assert strong["ratio"].to_numpy() == pytest.approx(1.0, abs=0.10)
    # the tables are current: the network column is today's response at the lines'
    # frequencies, about the case's operating point (issue 13: every site's mean draw
    # N (d TDP + (1 - d) idle) / eta added at its bus), which validation.json names
    import json

    from advisor.forcing import harmonic_amplitude_w

    case = load_case(VALIDATION.parent / "cases" / "ieee39-network.yaml")
    mean_mw = {  # d = 0.8, 0.8, 0.7, 0.6; 150 000 H100 (700 / 100 W) each, eta 0.9
        str(j.site.removeprefix("bus")): 0.15 * (j.duty * 700 + (1 - j.duty) * 100) / 0.9
        for j in case.jobs
    }
    recorded = json.loads((VALIDATION / folder / "validation.json").read_text())["network"]
    assert recorded["operating_point"]["added_loads_mw"] == pytest.approx(mean_mw, abs=1e-6)
    model = load_network(CASE, loads_w={int(b): mw * 1e6 for b, mw in mean_mw.items()})
    duty = {j.name: j.requested_duty for j in case.jobs}
    swing = json_swing(VALIDATION / folder / "validation.json")
    areas = _coherent_groups(model)
    for (job, bus, period), g in lines.groupby(["job", "bus", "iteration_period_s"]):
        g = g[g["output"].isin(["bus 12", NINE, BUS39])]
        n = g["harmonic"].unique()
        hb, ha = frequency_response(model, int(bus), n / period, [12], areas)
        want = np.abs(np.hstack([hb, ha])) * harmonic_amplitude_w(n, duty[job], swing[job])[:, None]
        keys = zip(g["output"], g["harmonic"], strict=True)
        net = dict(zip(keys, g["network_mhz"], strict=True))
        for q, out in enumerate(["bus 12", NINE, BUS39]):
            for i, k in enumerate(n):
                assert net[(out, k)] == pytest.approx(want[i, q] * 1e3, rel=1e-6, abs=1e-12)
    # a vanished harmonic (sin(n pi d) = 0: n = 5 at d = 0.8 and 0.6, n = 10 at d = 0.7) has
    # no line in the screen, and next to none in the simulation
    d = lines["job"].map(duty).to_numpy()
    gone = np.abs(np.sin(lines["harmonic"].to_numpy() * np.pi * d)) < 1e-9
    assert gone.any()
    assert (lines.loc[gone, "network_mhz"] == 0).all()
    assert not lines.loc[gone, "strong"].any()
    assert lines.loc[gone, "simulated_mhz"].max() < 0.01 * lines["simulated_mhz"].max()


def json_swing(path: Path) -> dict:
    import json

    return {j: v["swing_w"] for j, v in json.loads(path.read_text())["jobs"].items()}


def test_two_area_outputs_match_the_written_areas(model):
    from advisor.network.validate import two_area_outputs

    case = load_case(VALIDATION.parent / "cases" / "ieee39-network.yaml")
    outputs = two_area_outputs(case, model)
    nine = "buses_30_31_32_33_34_35_36_37_38"
    assert outputs[BUS39] == "buses_39"
    assert outputs[NINE] == nine
    assert outputs["bus 12"] == nine
    # areas named otherwise: only a site's bus has a two-area figure, its site's area
    from advisor.case import case_from_dict

    other = case_from_dict(NETWORK_CASE)
    outputs = two_area_outputs(other, model)
    assert outputs == {"bus 12": "new_england", "bus 36": "new_england", NINE: None,
                       BUS39: None}  # fmt: skip
