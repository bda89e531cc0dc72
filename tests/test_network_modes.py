"""Inter-area or local modes, and ``advisor modes --write-case --template`` (ANDES cases).

References, from outside this code:

* ANDES 2.0's own small-signal analysis (``ss.EIG``, its reduced state matrix and participation
  factors), run here on ``kundur/kundur_full.xlsx``: 0.647 Hz at ζ 0.034, 1.108 Hz at 0.087,
  1.141 Hz at 0.089; GENROU 1-2 participate most in the 1.108 Hz mode, 3-4 in the 1.141 Hz one.
* Kundur, *Power System Stability and Control*, 1994, example 12.6 (the two-area system): an
  inter-area mode near 0.64 Hz with little damping, gens 1-2 (area 1) against 3-4 (area 2), and
  a local mode near 1.1 Hz in each area; H = 6.5 s (gens 1-2) and 6.175 s (gens 3-4) on 900 MVA,
  so E = H S_n = 5.85 and 5.5575 GW s.
* The cases' own area data (ANDES ``Bus.area``): a mode that swings machines of one area only
  cannot be inter-area; NPCC's six areas.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

pytest.importorskip("andes")  # installed with the extra, as CI does

from advisor.case import load_case
from advisor.cli import app
from advisor.network import electromechanical_modes, load_network
from advisor.network import modes as network_modes

pytestmark = pytest.mark.network
KUNDUR = "kundur/kundur_full.xlsx"
runner = CliRunner()


@pytest.fixture(scope="module")
def kundur():
    model = load_network(KUNDUR)
    return model, electromechanical_modes(model)


@pytest.fixture(scope="module")
def kundur_eig():
    """ANDES's own EIG: frequencies [Hz], damping ratios and participation rows of its modes."""
    import logging

    import andes

    andes.config_logger(stream_level=logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ss = andes.load(andes.get_case(KUNDUR), setup=True, no_output=True, default_config=True)
        ss.PFlow.run()
        ss.TDS.init()
        ss.EIG.run()
    mu = np.asarray(ss.EIG.mu).ravel()
    return mu.imag / (2 * np.pi), -mu.real / np.abs(mu), np.asarray(ss.EIG.pfactors), ss


def _buses(model, idx):
    return {int(b) for b in model.machine_bus[idx]}


def _areas(model, idx):
    area = dict(zip(model.bus_ids, model.bus_area, strict=True))
    return {int(area[b]) for b in model.machine_bus[idx]}


def test_region_share_by_hand():
    # momenta E_i w_i = [1, -1, 1, -1]: cancelling inside each region -> 0; each region
    # swinging as a block -> 1; regions {0, 1, 2} and {3}: (|1 - 1 + 1| + |-1|) / 4 = 0.5
    share = network_modes.region_share
    shape = np.array([1.0, -1.0, 0.5, -0.5])
    energy = np.array([1.0, 1.0, 2.0, 2.0])
    assert share(shape, energy, np.array([0, 0, 1, 1])) == pytest.approx(0.0, abs=1e-15)
    assert share(shape, energy, np.array([0, 1, 0, 1])) == pytest.approx(1.0, rel=1e-15)
    assert share(shape, energy, np.array([0, 0, 0, 1])) == pytest.approx(0.5, rel=1e-15)


def test_coherent_regions_by_hand():
    # three regions of two machines; in the slowest mode A swings against B (C still), in the
    # next A and B together against C; machines of a region move alike in both, up to 10 %
    slow = np.array(
        [[1.0, 0.5], [0.9, 0.45], [-1.0, 0.5], [-0.95, 0.55], [0.0, -1.0], [0.05, -0.9]]
    )
    regions = network_modes.coherent_regions(slow)
    groups = {frozenset(np.flatnonzero(regions == r).tolist()) for r in set(regions.tolist())}
    assert groups == {frozenset({0, 1}), frozenset({2, 3}), frozenset({4, 5})}
    # one slow mode: the two sides of its shape
    regions = network_modes.coherent_regions(slow[:, :1])
    assert regions[0] == regions[1] != regions[2] == regions[3]


def test_machines_that_barely_move_are_in_no_group():
    # Kundur's 1.108 Hz rotor-speed shape (real parts): gens 3-4 move a fifth of gen 2
    one, two = network_modes._groups(np.array([-0.76, 1.0, 0.19, -0.20]))
    assert (list(one), list(two)) == ([1], [0])
    # a side whose machines all swing under SWING_SHARE of the largest keeps its own largest
    # ones (heavy equivalents swinging little against light machines)
    small = network_modes.SWING_SHARE * 0.8
    one, two = network_modes._groups(np.array([1.0, 0.9, -small, -small / 2, -small / 5]))
    assert (list(one), list(two)) == ([0, 1], [2, 3])


def test_kundur_modes_against_andes_and_the_book(kundur, kundur_eig):
    model, modes = kundur
    f_eig, zeta_eig, _, _ = kundur_eig
    assert len(modes) == 3
    for mode in modes:
        k = np.argmin(np.abs(f_eig - mode.frequency_hz))
        assert mode.frequency_hz == pytest.approx(f_eig[k], abs=0.002)
        assert mode.damping_ratio == pytest.approx(zeta_eig[k], abs=0.003)
    inter, local_1, local_2 = modes
    assert inter.kind == "inter-area"
    assert inter.frequency_hz == pytest.approx(0.64, abs=0.02)  # the book's ~0.64 Hz
    assert inter.damping_ratio < 0.05
    assert {frozenset(_buses(model, g)) for g in inter.groups} == {
        frozenset({1, 2}),
        frozenset({3, 4}),
    }
    assert [m.kind for m in (local_1, local_2)] == ["local", "local"]
    assert all(1.0 < m.frequency_hz < 1.2 for m in (local_1, local_2))  # the book's ~1.1 Hz


def test_kundur_local_modes_swing_the_machines_andes_names(kundur, kundur_eig):
    # each local mode's groups are the two machines of one area with ANDES's largest rotor
    # participation; the other area's machines barely move and are in no group
    model, modes = kundur
    f_eig, _, pf, ss = kundur_eig
    names = list(ss.EIG.x_name)
    for mode, area in zip(modes[1:], (1, 2), strict=True):
        k = np.argmin(np.abs(f_eig - mode.frequency_hz))
        rotor = {}
        for i, name in enumerate(model.machine_names):
            rotor[i] = sum(
                abs(pf[k, names.index(f"{v} GENROU {name}")]) for v in ("delta", "omega")
            )
        top_two = set(sorted(rotor, key=rotor.get)[-2:])
        one, two = mode.groups
        assert {len(one), len(two)} == {1}
        assert set(one) | set(two) == top_two
        assert _areas(model, np.concatenate(mode.groups)) == {area}
        assert mode.region_share < network_modes.INTER_AREA_SHARE


def test_modes_inside_one_area_are_local(kundur):
    model, modes = kundur
    inside = [m for m in modes if len(_areas(model, np.concatenate(m.groups))) == 1]
    assert len(inside) == 2
    assert all(m.kind == "local" for m in inside)


def test_write_case_on_kundur_writes_the_inter_area_mode(tmp_path):
    out = tmp_path / "kundur.yaml"
    res = runner.invoke(app, ["modes", KUNDUR, "--write-case", str(out)])
    assert res.exit_code == 0, res.output
    data = yaml.safe_load(out.read_text())
    (mode,) = data["modes"]
    assert mode["frequency_hz"] == pytest.approx(0.647, abs=0.002)  # ANDES EIG 0.6469
    assert data["areas"] == {
        "buses_1_2": {"kinetic_energy_gws": pytest.approx(2 * 6.5 * 0.9)},
        "buses_3_4": {"kinetic_energy_gws": pytest.approx(2 * 6.175 * 0.9)},
    }
    assert sorted(map(sorted, mode["between"])) == [["buses_1_2"], ["buses_3_4"]]


def test_written_local_modes_count_only_the_machines_that_swing(tmp_path, kundur):
    # with --local every mode is written; a local mode's groups are the areas of its two
    # machines only, so its equivalent is E_eq = 5.85 * 5.85 / 11.7 GW s for area 1's mode
    # (5.5575 / 2 for area 2's), not the whole system's split by phase
    from advisor.grid import participations_from_groups

    out = tmp_path / "kundur.yaml"
    res = runner.invoke(app, ["modes", KUNDUR, "--write-case", str(out), "--local"])
    assert res.exit_code == 0, res.output
    data = yaml.safe_load(out.read_text())
    names = list(data["areas"])
    energy = np.array([data["areas"][a]["kinetic_energy_gws"] for a in names])
    assert len(names) == 4  # every machine in an area
    by_freq = {round(m["frequency_hz"], 2): m for m in data["modes"]}  # 0.65, 1.11, 1.14
    assert len(by_freq) == 3
    for f, e_eq in ((0.65, 11.7 * 11.115 / 22.815), (1.11, 5.85 / 2), (1.14, 5.5575 / 2)):
        mode = by_freq[f]
        masks = tuple(np.array([[a in g for a in names]]) for g in mode["between"])
        _, got = participations_from_groups(energy, masks)
        assert got[0] == pytest.approx(e_eq, rel=1e-4)
    assert sorted(map(sorted, by_freq[1.11]["between"])) == [["buses_1"], ["buses_2"]]
    assert sorted(map(sorted, by_freq[1.14]["between"])) == [["buses_3"], ["buses_4"]]


def test_machines_that_swing_in_no_written_mode_share_an_area(kundur):
    # area 1's local mode alone: gens 1 and 2 each an area of the mode, gens 3-4 (barely
    # moving) an area of their own in no group, 2 x 5.5575 GW s; no bus is put there, since
    # a site in it would have no coupling to the mode
    from advisor.network.casefile import bus_areas, case_fragment

    model, modes = kundur
    local = next(m for m in modes if 1.10 < m.frequency_hz < 1.12)
    fragment = case_fragment(model, [local])
    assert fragment["areas"] == {
        "buses_1": {"kinetic_energy_gws": pytest.approx(5.85)},
        "buses_2": {"kinetic_energy_gws": pytest.approx(5.85)},
        "buses_3_4": {"kinetic_energy_gws": pytest.approx(2 * 5.5575)},
    }
    (written,) = fragment["modes"]
    assert sorted(map(sorted, written["between"])) == [["buses_1"], ["buses_2"]]
    where = bus_areas(model, [local])
    assert set(where.values()) <= {"buses_1", "buses_2"}
    assert where[1] == "buses_1"
    assert where[2] == "buses_2"


TEMPLATE = {
    "name": "two campuses on Kundur's system",
    "max_deviation_mhz": 50,
    "sites": {
        "west": {"bus": 7, "efficiency": 0.9},
        "east": {"bus": 9, "efficiency": 0.9},
    },
    "jobs": [
        {"name": "a", "site": "west", "gpus": 50_000, "iteration_period_s": 1.6, "duty": 0.8},
        {"name": "b", "site": "east", "gpus": 50_000, "iteration_period_s": 4.0, "duty": 0.7},
    ],
}


def test_template_without_areas_and_modes(tmp_path):
    template = tmp_path / "my-case.yaml"
    template.write_text(yaml.safe_dump(TEMPLATE))
    out = tmp_path / "net.yaml"
    res = runner.invoke(
        app, ["modes", KUNDUR, "--write-case", str(out), "--template", str(template)]
    )
    assert res.exit_code == 0, res.output
    case = load_case(out)
    assert set(case.areas) == {"buses_1_2", "buses_3_4"}
    # bus 7 (area 1's load) swings with gens 1-2 in the inter-area mode, bus 9 with gens 3-4
    assert case.sites["west"].area == "buses_1_2"
    assert case.sites["east"].area == "buses_3_4"
    assert case.max_deviation_mhz == 50
    assert [j.name for j in case.jobs] == ["a", "b"]
    assert case.provenance["model"] == KUNDUR


@pytest.mark.parametrize(
    ("change", "field", "value"),
    [
        (lambda d: d["jobs"][1].update(duty=1.5), "jobs[1].duty", "1.5"),
        (lambda d: d.update(max_deviation_mhz=-3), "max_deviation_mhz", "-3"),
        (lambda d: d["sites"]["east"].update(bus=99), "sites.east.bus", "99"),
        (lambda d: d["sites"]["east"].pop("bus"), "sites.east.bus", "buses_1_2"),
        (lambda d: d["jobs"][0].update(site="north"), "jobs[0].site", "north"),
    ],
)
def test_template_with_a_bad_field(tmp_path, change, field, value):
    data = yaml.safe_load(yaml.safe_dump(TEMPLATE))
    change(data)
    template = tmp_path / "my-case.yaml"
    template.write_text(yaml.safe_dump(data))
    out = tmp_path / "net.yaml"
    res = runner.invoke(
        app, ["modes", KUNDUR, "--write-case", str(out), "--template", str(template)]
    )
    assert res.exit_code == 2
    assert str(template) in res.stderr
    assert field in res.stderr
    assert value in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


@pytest.mark.parametrize("args", [["--template", "my-case.yaml"], ["--local"]])
def test_write_case_options_without_write_case(args):
    res = runner.invoke(app, ["modes", KUNDUR, *args])
    assert res.exit_code == 2
    assert f"{args[0]}: applies to --write-case only" in res.stderr
    assert res.stdout == ""


# ---- a third ANDES case: NPCC, 140 buses, 48 machines, six areas ----------------------------
# (the reduced eigen path takes about 1 s here, the dense one took 35-55 s on two shared cores:
# tests/test_network_sparse.py compares them; the load and the modes stay with the slow tests)
NPCC = "npcc/npcc.xlsx"


@pytest.fixture(scope="module")
def npcc():
    model = load_network(NPCC)
    return model, electromechanical_modes(model)


@pytest.mark.slow  # NPCC's load and modes: 3-10 s on two shared cores (.ci/run runs them)
def test_npcc_inter_area_and_local_modes(npcc):
    model, modes = npcc
    inter = [m for m in modes if m.kind == "inter-area"]
    local = [m for m in modes if m.kind == "local"]
    # slow coherency: six areas swing against each other in at least five inter-area modes,
    # and these are the slowest (Kundur sec. 12.1: inter-area 0.1-0.7 Hz, local 0.8-2 Hz)
    assert len(inter) >= 5
    assert max(m.frequency_hz for m in inter) < min(m.frequency_hz for m in local)
    assert max(m.frequency_hz for m in inter) < 0.8
    # the slowest mode swings areas 4-5 against areas 1, 2, 3 and 6 (the case's own areas)
    slowest = modes[0]
    assert slowest.kind == "inter-area"
    assert slowest.frequency_hz < 0.3
    assert {frozenset(_areas(model, g)) for g in slowest.groups} == {
        frozenset({4, 5}),
        frozenset({1, 2, 3, 6}),
    }
    # a mode that swings the machines of one area only is local
    inside = [m for m in modes if len(_areas(model, np.concatenate(m.groups))) == 1]
    assert len(inside) >= 10
    assert all(m.kind == "local" for m in inside)


@pytest.mark.slow
def test_npcc_written_areas_hold_every_machine(npcc):
    # every machine is in an area (here every machine swings in some inter-area mode); each
    # mode's E_eq from the written areas is the network mode's own (the machines that swing),
    # to the file's 1e-6 GW s rounding
    from advisor.grid import participations_from_groups
    from advisor.network.casefile import area_members, case_fragment

    model, modes = npcc
    inter = [m for m in modes if m.kind == "inter-area"]
    members = area_members(model, inter)
    every = np.sort(np.concatenate(list(members.values())))
    assert every.tolist() == list(range(len(model.machine_names)))
    fragment = case_fragment(model, inter)
    names = list(fragment["areas"])
    energy = np.array([fragment["areas"][a]["kinetic_energy_gws"] for a in names])
    for mode, written in zip(inter, fragment["modes"], strict=True):
        masks = tuple(np.array([[a in g for a in names]]) for g in written["between"])
        _, e_eq = participations_from_groups(energy, masks)
        assert e_eq[0] * 1e9 == pytest.approx(mode.equivalent_energy_j, rel=1e-5)
