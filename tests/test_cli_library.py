"""What the commands computed themselves and the library now owns (the split of ``advisor/cli``).

``advisor screen``'s choice of screen (``screen.screen_case``), ``advisor modes``' JSON rows
(``network.modes.modes_record``) and ``advisor validate --write-case``'s rule for the studies
kept in a case's ``validation`` block (``network.validate.merged_validation``). The commands'
own tests (tests/test_screen.py, tests/test_network*.py, tests/test_margin.py) check their
output through the command; these check the library functions themselves.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from advisor.case import load_case
from advisor.network.validate import merged_validation
from advisor.screen import screen, screen_case


def _same(a, b) -> bool:
    return json.dumps(a.to_dict(), sort_keys=True) == json.dumps(b.to_dict(), sort_keys=True)


def test_screen_case_is_the_two_area_screen_on_a_case_without_a_network():
    case = load_case("three-area")
    assert case.grid is None
    assert _same(screen_case(case), screen(case))
    assert _same(screen_case("three-area", two_area=True), screen(case))


def test_screen_case_screens_a_network_case_on_its_network_unless_two_area():
    pytest.importorskip("andes")
    from advisor.network.screen import network_screen

    case = load_case("ieee39-network")
    assert case.grid is not None
    on_network = screen_case(case)
    assert _same(on_network, network_screen(case))
    two_area = screen_case(case, two_area=True)
    assert _same(two_area, screen(case))
    # the two screens differ here, so the choice is seen (the network's outputs are its buses
    # and centres of inertia, not the case's areas)
    assert not _same(on_network, two_area)


def entry(output: str, share: float, amplitude_mw: float, mode: str | None = None) -> dict:
    out = {"output": output, "error_share": share, "amplitude_mw": amplitude_mw}
    return out if mode is None else {**out, "mode": mode}


def test_merged_validation_keeps_other_amplitudes_and_replaces_the_same():
    old = {
        "outputs": [entry("a", 0.02, 100.0), entry("a", 0.03, 300.0), entry("b", 0.01, 300.0)],
        "source": "first study",
    }
    new = {"outputs": [entry("a", 0.05, 300.0)], "source": "second study"}
    got = merged_validation(old, new)
    assert got["outputs"] == [entry("a", 0.02, 100.0), entry("b", 0.01, 300.0), *new["outputs"]]
    assert got["source"] == "first study; second study"


def test_merged_validation_tells_modes_apart_and_keeps_what_it_cannot_read():
    old = {"outputs": [entry("a", 0.02, 100.0, mode="z1"), "not an entry"]}
    new = {"outputs": [entry("a", 0.04, 100.0, mode="z2")]}
    got = merged_validation(old, new)
    assert got == {"outputs": [*old["outputs"], *new["outputs"]]}  # no source on either side


@pytest.mark.parametrize("old", [None, {}, {"outputs": "x"}, ["outputs"]])
def test_merged_validation_without_an_old_block_is_the_new_one(old):
    new = {"outputs": [entry("a", 0.02, 100.0)], "source": "s"}
    assert merged_validation(old, new) is new


def test_modes_record_holds_each_mode_in_plain_units():
    pytest.importorskip("andes")
    from advisor.network import electromechanical_modes, load_network
    from advisor.network.modes import modes_record

    model = load_network("kundur/kundur_full.xlsx", None)
    modes = electromechanical_modes(model)
    record = modes_record(model, modes)
    assert list(record) == ["model", "sha256", "modes", "machines", "machine_buses"]
    assert len(record["modes"]) == len(modes) >= 1
    json.dumps(record, allow_nan=False)  # plain JSON values
    for i, (row, m) in enumerate(zip(record["modes"], modes, strict=True)):
        assert row["mode"] == i
        assert row["frequency_hz"] == m.frequency_hz
        assert row["group_1_energy_gws"] * 1e9 == pytest.approx(m.group_energy_j[0], rel=1e-12)
        e1, e2 = row["group_1_energy_gws"], row["group_2_energy_gws"]
        assert row["equivalent_energy_gws"] == pytest.approx(e1 * e2 / (e1 + e2), rel=1e-12)
        z = np.array([mag * np.exp(1j * np.radians(deg)) for mag, deg in row["shape"]])
        np.testing.assert_allclose(z, m.shape, atol=1e-12)
        buses = set(row["group_1_buses"]) | set(row["group_2_buses"])
        assert buses <= set(record["machine_buses"])
