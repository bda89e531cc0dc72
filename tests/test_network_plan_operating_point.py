"""A network plan holds at its own operating point (``advisor[network]``).

The optimiser plans on the network linearised about the request's operating point (every site's
mean draw at the requested sizes). A plan that resizes a job moves that mean draw, and the
linearised response with it, so a plan sitting exactly on the limit there can exceed it at its
own operating point. The reference here is the network screen of the planned case, which
linearises about the plan's own mean draws, independently of what the optimiser planned on.
"""

from __future__ import annotations

import pytest
import yaml

pytest.importorskip("andes")  # installed with the extra, as CI does

from advisor import optimize
from advisor.case import case_from_dict
from advisor.network.lines import network_study
from advisor.network.screen import network_screen
from advisor.optimizer.plan import _optimize
from advisor.simulate import planned_case

pytestmark = pytest.mark.network

# one fixed-schedule job at bus 21, asked 3.3x over the limit: the plan resizes it to about a
# third, and its mean draw falls from 258 MW to 79 MW
CASE = yaml.safe_load(
    """
name: plan at its own operating point
max_deviation_mhz: 20
rule: envelope
harmonics: 10
areas:
  new_england: {kinetic_energy_gws: 30.74}
  new_york: {kinetic_energy_gws: 59.95}
modes:
  - {name: inter-area, frequency_hz: 0.641, damping_ratio: 0.185,
     between: [[new_england], [new_york]]}
grid: {model: network, case: ieee39/ieee39_full.xlsx, observe_buses: [21]}
sites:
  bus21: {area: new_england, efficiency: 0.9, bus: 21}
jobs:
  - {name: solo, site: bus21, gpus: 400000, min_gpus: 1000, iteration_period_s: 3.0, duty: 0.8}
"""
)


@pytest.mark.slow  # two network plans and their screens, 16 s: in CI's second step
def test_a_network_plan_is_screened_and_replanned_at_its_own_operating_point():
    case = case_from_dict(CASE)
    # what the optimiser planned before: the plan at the request's operating point, exactly on
    # the limit there, is over it at its own (the lighter load raises bus 21's response)
    first = _optimize(case, network_study(case), None, False)
    assert first.status == "optimal"
    at_own = network_screen(planned_case(case, first))
    assert not at_own.safe
    assert at_own.jobs["margin_mhz"].min() < 0

    result = optimize(case, remedies=False)
    assert result.status == "optimal"
    assert any("planned again on the network linearised there" in n for n in result.notes)
    n = int(result.plan["n_gpu"].iloc[0])
    assert 0 < n < int(first.plan["n_gpu"].iloc[0])
    # the reference: the plan screened about its own mean draw passes, and its provenance says
    # which operating point the optimiser planned on at last
    again = network_screen(planned_case(case, result))
    assert again.safe
    planned_mw = again.network["operating_point"]["added_loads_mw"]["21"]
    assert result.network["operating_point"]["added_loads_mw"]["21"] == pytest.approx(
        planned_mw, rel=2e-3
    )  # re-planned at the first plan's draw, checked at its own (81 GPUs apart)
