r"""Uncertain modes (issue 18, item 2): intervals of modal frequency and damping.

The reference everywhere is a dense grid over the box :math:`[f_{lo}, f_{hi}] \times
[\zeta_{lo}, \zeta_{hi}]`: scalar modes at every grid point, computed by eq. (5) typed out in
:mod:`tests.paper_reference` or by the advisor's own scalar screen (which ``test_paper.py`` and
``test_seeded_bugs.py`` hold to the paper). An interval case must be at least as bad as every
grid point, and no worse than the grid's worst by more than the grid's resolution allows.

The tolerance of a grid, derived. At the least damping, a line's response is
:math:`\propto 1/\sqrt{q(x)}` with :math:`x = f_k^2` and :math:`q(x) = (x - f^2)^2 + 4\zeta^2
f^2 x`, a parabola of leading coefficient 1, least at the worst :math:`x_c` (its vertex, or an
end of the interval when clipped). On a grid uniform in :math:`x` of step :math:`\Delta` that
holds both ends, a point lies within :math:`\Delta/2` of :math:`x_c` (at :math:`x_c` itself when
it is an end), where :math:`q \le q(x_c) + (\Delta/2)^2` (the vertex: exactly
:math:`(x-x_c)^2`). So the grid's worst is at least the true worst times
:math:`1/\sqrt{1 + (\Delta/2)^2/q(x_c)} \ge 1 - (\Delta/2)^2 / (2 q(x_c))`, and
:math:`q(x_c) \ge q(x^*) = 4\zeta^2 f^4 (1 - \zeta^2)` (the unconstrained least value). The
tie-line swing is the same with :math:`u = f^2/f_k^2` and :math:`h(u) = (1-u)^2 + 4\zeta^2 u`,
least value :math:`4\zeta^2(1-\zeta^2)`.

Seeded bugs (each on a scratch copy of the package, ``PYTHONPATH=/tmp/mut``; with it, the test
named fails, and without it, it passes):

=================================================  ===============================================
seeded bug (one-line mutation)                     tests that fail with it
=================================================  ===============================================
the largest damping: ``ModalGrid.mode_at`` passes  ``test_screen_is_the_worst_of_scalar_screens``,
``z_box[mode, 1]`` to ``worst_case_mode``          ``test_danger_bands_contain_every_point_s``,
                                                   ``test_plan_holds_at_every_point_of_the_box``,
                                                   ``test_packaged_uncertain_case_plans_safely_
                                                   over_its_box`` (6 of 22 then)
the vertex without its damping term:               ``test_worst_mode_is_the_dense_grid_maximum``,
``x = f2`` in ``worst_case_mode``                  ``test_screen_is_the_worst_of_scalar_screens``
the midpoint mode in the coefficients:             the same four as the largest damping
``ModalGrid.mode_at`` returns the nominal arrays
for an uncertain grid
the trace through the midpoint only:               ``test_verify_upper_figure_covers_every_point_
``ModalGrid.sample_modes`` returns the nominal     of_the_box`` (slow)
mode for an uncertain grid
=================================================  ===============================================
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

import advisor
from advisor.case import case_from_dict
from advisor.cli import app
from advisor.coefficients import Study
from advisor.errors import CaseError
from advisor.grid import worst_case_mode, worst_case_sum_check
from advisor.scenarios import Scenarios
from advisor.simulate import planned_case
from tests import paper_reference as ref
from tests.conftest import two_area_data

F_BOX = (0.58, 0.66)
Z_BOX = (0.02, 0.05)
#: Points of the dense grid in x = f_k^2 (both ends included) for the screens' comparisons.
GRID_POINTS = 41


def _x_grid(lo: float, hi: float, points: int) -> np.ndarray:
    """A grid uniform in x = f_k^2 over [lo^2, hi^2], its ends exactly lo and hi [Hz]."""
    fk = np.sqrt(np.linspace(lo * lo, hi * hi, points))
    fk[0], fk[-1] = lo, hi
    return fk


def _deficit(step_x: float, f_hz, zeta: float):
    """The grid's relative shortfall bound of the module docstring, (step/2)^2 / (2 q*)."""
    q_star = 4.0 * zeta**2 * np.asarray(f_hz, float) ** 4 * (1.0 - zeta**2)
    return (0.5 * step_x) ** 2 / (2.0 * q_star)


# ---- the schema ------------------------------------------------------------------------------
def _data(frequency=F_BOX, damping=Z_BOX, **over):
    data = two_area_data(**over)
    data["modes"][0]["frequency_hz"] = (
        list(frequency) if isinstance(frequency, tuple) else frequency
    )
    data["modes"][0]["damping_ratio"] = list(damping) if isinstance(damping, tuple) else damping
    return data


def test_intervals_load_and_scalars_stay_scalars():
    case = case_from_dict(_data())
    mode = case.modes[0]
    assert mode.frequency_bounds_hz == F_BOX
    assert mode.damping_bounds == Z_BOX
    assert mode.uncertain
    assert mode.nominal_frequency_hz == pytest.approx(0.62, rel=1e-12)
    scalar = case_from_dict(_data(0.6, 0.03)).modes[0]
    assert scalar.frequency_hz == 0.6
    assert not scalar.uncertain
    assert scalar.frequency_bounds_hz == (0.6, 0.6)


@pytest.mark.parametrize(
    ("frequency", "damping", "field", "words"),
    [
        ((0.66, 0.58), Z_BOX, "modes[0].frequency_hz", "lo <= hi"),
        (F_BOX, (0.05, 0.02), "modes[0].damping_ratio", "lo <= hi"),
        ([0.6], Z_BOX, "modes[0].frequency_hz", "at least 2 items"),
        (F_BOX, [0.01, 0.02, 0.03], "modes[0].damping_ratio", "at most 2 items"),
        ((0.0, 0.6), Z_BOX, "modes[0].frequency_hz[0]", "greater than 0"),
        (F_BOX, (0.02, 1.0), "modes[0].damping_ratio[1]", "less than 1"),
        (F_BOX, (0.02, float("nan")), "modes[0].damping_ratio[1]", "finite"),
        (F_BOX, [0.02, "a"], "modes[0].damping_ratio[1]", "valid number"),
    ],
)
def test_bad_intervals_name_the_field(tmp_path, frequency, damping, field, words):
    """A bad interval is a CaseError naming the field path, and exit 2 from the command line
    with one line on stderr and no traceback."""
    with pytest.raises(CaseError) as err:
        case_from_dict(_data(frequency, damping), "x.yaml")
    assert f"x.yaml: {field}: " in str(err.value)
    assert words in str(err.value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(_data(frequency, damping)))
    result = CliRunner().invoke(app, ["screen", str(path)])
    assert result.exit_code == 2
    assert isinstance(result.exception, SystemExit)
    assert result.stderr.startswith("error: ")
    assert "Traceback" not in result.output
    assert f"{field}: " in result.stderr


def test_scalar_errors_keep_their_hints():
    """A scalar damping given in per cent still gets the fraction hint (the union's tag is no
    part of the field path)."""
    with pytest.raises(CaseError, match=r"modes\[0\]\.damping_ratio: .*3 % is 0\.03"):
        case_from_dict(_data(0.6, 3), "x.yaml")


def test_network_grid_refuses_intervals():
    data = _data()
    data["grid"] = {"model": "network", "case": "ieee39/ieee39_full.xlsx"}
    data["sites"]["bus12"]["bus"] = 12
    with pytest.raises(CaseError, match=r"modes\[0\]\.frequency_hz: an interval belongs to a two"):
        case_from_dict(data, "x.yaml")


def test_scenario_tables_refuse_intervals():
    with pytest.raises(CaseError, match=r"modes\[0\]\.frequency_hz: an interval"):
        Scenarios.of_case(case_from_dict(_data()), [0, 1])


# ---- one line: the exact worst against a dense grid ------------------------------------------
def _random_boxes(seed: int, count: int):
    """Lines and boxes: f in 0.1-1.5 Hz, boxes around 0.2-1 Hz of 0-30 % width, damping within
    0.005-0.3, so that some lines fall inside their box (the vertex) and some outside (an end)."""
    rng = np.random.default_rng(seed)
    lo = rng.uniform(0.2, 1.0, count)
    hi = lo * (1.0 + rng.uniform(0.0, 0.3, count))
    z_lo = rng.uniform(0.005, 0.15, count)
    z_hi = z_lo * (1.0 + rng.uniform(0.0, 1.0, count))
    inside = rng.uniform(lo, hi)
    f = np.where(rng.uniform(size=count) < 0.5, inside, rng.uniform(0.1, 1.5, count))
    return f, lo, hi, z_lo, z_hi


def test_worst_mode_is_the_dense_grid_maximum():
    """Per line, eq. (5) at the worst mode is the largest over a dense grid of the box (to the
    grid's resolution, module docstring) and never below any grid point."""
    f, lo, hi, z_lo, z_hi = _random_boxes(18, 200)
    fk, zeta = worst_case_mode(f, lo, hi, z_lo)
    assert np.all((fk >= lo) & (fk <= hi))
    assert np.array_equal(zeta, z_lo)
    worst = ref.modal_gain_hz_per_w(f, fk, zeta)
    points = 801
    interior = 0
    for i in range(f.size):
        fk_grid = _x_grid(lo[i], hi[i], points)[:, None]
        z_grid = np.linspace(z_lo[i], z_hi[i], 11)[None, :]
        dense = ref.modal_gain_hz_per_w(f[i], fk_grid, z_grid)
        assert worst[i] >= dense.max() * (1 - 1e-12), i
        step = (hi[i] ** 2 - lo[i] ** 2) / (points - 1)
        assert dense.max() >= worst[i] * (1 - _deficit(step, f[i], z_lo[i]) - 1e-12), i
        interior += bool(lo[i] < fk[i] < hi[i])
    assert 20 < interior < 180  # both the vertex and the clipped ends were exercised


def test_tie_line_worst_is_the_dense_grid_maximum():
    """The tie-line swing f_k^2/D: its worst (u = f^2/f_k^2 at 1 - 2 zeta^2, clipped) is the
    largest over a dense grid, uniform in u, to the grid's resolution."""
    f, lo, hi, z_lo, z_hi = _random_boxes(19, 200)
    fk, zeta = worst_case_mode(f, lo, hi, z_lo, tie_line=True)

    def swing(f, fk, z):  # T_s |delta| / (|b| P): f_k^2 / sqrt((f_k^2 - f^2)^2 + (2 z f_k f)^2)
        return fk**2 / np.sqrt((fk**2 - f**2) ** 2 + (2 * z * fk * f) ** 2)

    worst = swing(f, fk, zeta)
    points = 801
    for i in range(f.size):
        u = np.linspace(f[i] ** 2 / hi[i] ** 2, f[i] ** 2 / lo[i] ** 2, points)
        fk_grid = f[i] / np.sqrt(u)
        fk_grid[0], fk_grid[-1] = hi[i], lo[i]
        z_grid = np.linspace(z_lo[i], z_hi[i], 11)[None, :]
        dense = swing(f[i], fk_grid[:, None], z_grid)
        assert worst[i] >= dense.max() * (1 - 1e-12), i
        h_star = 4 * z_lo[i] ** 2 * (1 - z_lo[i] ** 2)
        deficit = (0.5 * (u[1] - u[0])) ** 2 / (2 * h_star)
        assert dense.max() >= worst[i] * (1 - deficit - 1e-12), i


def test_sum_of_worsts_bounds_the_worst_of_the_sum():
    """The envelope rule's sum over the harmonics of one job on one uncertain mode: the sum of
    per-line worsts (the advisor's figure) is at least the dense grid's worst of the sum, and
    the exact worst of the sum (a 1-D search over f_k at the least damping) lies between the
    two."""
    rng = np.random.default_rng(20)
    ratios = []
    for _ in range(40):
        period = rng.uniform(1.0, 6.0)
        duty = rng.uniform(0.3, 0.9)
        n = np.arange(1, 11)
        f = n / period
        a = ref.line_amplitude_w(n, duty)
        lo = rng.uniform(0.25, 0.8)
        hi = lo * (1 + rng.uniform(0.02, 0.3))
        z_lo = rng.uniform(0.01, 0.1)
        z_hi = 2 * z_lo
        fk, z = worst_case_mode(f, lo, hi, z_lo)
        bound = float((a * ref.modal_gain_hz_per_w(f, fk, z)).sum())
        fk_grid = _x_grid(lo, hi, 2001)[:, None, None]
        z_grid = np.linspace(z_lo, z_hi, 5)[None, :, None]
        dense = (a * ref.modal_gain_hz_per_w(f, fk_grid, z_grid)).sum(axis=-1).max()
        assert bound >= dense * (1 - 1e-12)
        # the check's weights: a_i times eq. (5)'s factor b^2 f_s / (4 pi E_eq) (its f / D apart)
        common = ref.B**2 * ref.FS_HZ / (4 * np.pi * ref.E_EQ_J)
        exact, bound_check = worst_case_sum_check(f, a * common, lo, hi, z_lo)
        assert bound_check == pytest.approx(bound, rel=1e-9)
        assert dense * (1 - 1e-12) <= exact <= bound * (1 + 1e-12)
        ratios.append(bound / exact)
    # the bound is not the exact worst in general: it is above it somewhere
    assert max(ratios) > 1.001


# ---- the screen ------------------------------------------------------------------------------
def _fleet_data(rule: str):
    """Two jobs on the two-area system, lines inside and around the box: a 100 000-GPU job at
    T = 3.2 s (its 2nd harmonic 0.625 Hz inside) and a 30 000-GPU job at T = 1.55 s, plus a
    second, known mode so that a scalar mode sits beside the interval."""
    data = _data(rule=rule)
    data["modes"].append(
        {
            "name": "other",
            "frequency_hz": 0.3,
            "damping_ratio": 0.08,
            "between": [["area1"], ["area2"]],
        }
    )
    data["jobs"] = [
        {
            "name": "a",
            "site": "bus12",
            "gpus": 100_000,
            "min_gpus": 10_000,
            "iteration_period_s": 3.2,
            "duty": 0.7,
            "schedule": {"kind": "padding", "max_iteration_period_s": 4.5},
        },
        {
            "name": "b",
            "site": "bus12",
            "gpus": 30_000,
            "min_gpus": 5_000,
            "iteration_period_s": 1.55,
            "duty": 0.6,
        },
    ]
    return data


def _at(data, fk: float, zeta: float):
    """The case with the uncertain mode at one point of its box."""
    point = copy.deepcopy(data)
    point["modes"][0]["frequency_hz"] = float(fk)
    point["modes"][0]["damping_ratio"] = float(zeta)
    return case_from_dict(point)


def _box_points(points: int = GRID_POINTS):
    return [(fk, z) for fk in _x_grid(*F_BOX, points) for z in (Z_BOX[0], 0.035, Z_BOX[1])]


@pytest.fixture(scope="module", params=["line", "envelope"])
def screened(request):
    data = _fleet_data(request.param)
    box = advisor.screen(case_from_dict(data))
    points = [advisor.screen(_at(data, fk, z)) for fk, z in _box_points()]
    return request.param, data, box, points


def test_screen_is_the_worst_of_scalar_screens(screened):
    """Row by row, the interval case's deviation is at least every grid point's; under ``line``
    a job's row is the worst line's worst, so it equals the grid's worst to the grid's
    resolution; under ``envelope`` it is the sum of per-line worsts, and at most the grid's worst
    per line summed. The floor N*_min is the grid's least (at f_lo, zeta_lo, a grid point)."""
    rule, data, box, points = screened
    dev = np.array([p.jobs["deviation_mhz"].to_numpy() for p in points])  # (G, rows)
    fleet = np.array([p.fleet["deviation_mhz"].to_numpy() for p in points])
    assert np.all(box.jobs["deviation_mhz"].to_numpy() >= dev.max(axis=0) * (1 - 1e-12))
    assert np.all(box.fleet["deviation_mhz"].to_numpy() >= fleet.max(axis=0) * (1 - 1e-12))
    floors = np.array([p.jobs["n_star_min"].to_numpy() for p in points])
    assert box.jobs["n_star_min"].to_numpy() == pytest.approx(floors.min(axis=0), rel=1e-12)
    tie = np.array([p.jobs["tie_line_mw"].to_numpy() for p in points])
    assert np.all(box.jobs["tie_line_mw"].to_numpy() >= tie.max(axis=0) * (1 - 1e-12))
    crossing = np.array([p.jobs["crossing_time_s"].to_numpy() for p in points])
    assert np.all(box.jobs["crossing_time_s"].to_numpy() <= crossing.min(axis=0))

    study = Study.from_case(case_from_dict(data))
    f_hz, c = study.coefficients()  # (K, O, J, N): the interval case's worst per line
    step = (F_BOX[1] ** 2 - F_BOX[0] ** 2) / (GRID_POINTS - 1)
    deficit = _deficit(step, f_hz, Z_BOX[0])
    deficit[1] = 0.0  # the known mode: every grid point is its only point
    lines = c * study.fleet.n_gpu[:, None] * 1e3  # mHz
    # under either rule, at the grid point nearest a line's worst the row is at least that line
    # there, so the grid's worst of a row is at least max_n (1 - deficit_n) worst_n
    least = (lines * (1 - deficit)).max(axis=-1)  # (K, O, J)
    by_row = np.moveaxis(least, 2, 0).reshape(-1)  # job, mode, area: the job table's order
    assert np.all(dev.max(axis=0) >= by_row * (1 - 1e-12))
    if rule == "line":
        # a job's row is its largest line, whose worst is the largest line's worst: equal to the
        # grid's worst within the resolution above, and never below it
        assert np.all(dev.max(axis=0) <= box.jobs["deviation_mhz"].to_numpy() * (1 + 1e-12))
        top = np.moveaxis(lines.max(axis=-1), 2, 0).reshape(-1)
        assert box.jobs["deviation_mhz"].to_numpy() == pytest.approx(top, rel=1e-12)
    # the interval case is unsafe somewhere the box's centre alone would not show
    centre = advisor.screen(_at(data, np.mean(F_BOX), np.mean(Z_BOX)))
    assert box.fleet["deviation_mhz"].max() > 1.5 * centre.fleet["deviation_mhz"].max()


def _inside(band, bands, tol=1e-7):
    return any(lo - tol <= band[0] and band[1] <= hi + tol for lo, hi in bands)


def test_danger_bands_contain_every_point_s(screened):
    """Every danger band of every grid point lies inside a danger band of the interval case."""
    _, _, box, points = screened
    for p in points:
        for mine, theirs in zip(box.jobs["danger_bands"], p.jobs["danger_bands"], strict=True):
            assert all(_inside(b, mine) for b in theirs), (theirs, mine)
    # and they are wider than the centre's: the box widens them
    widths = [sum(b - a for a, b in row) for row in box.jobs["danger_bands"]]
    centre = [sum(b - a for a, b in row) for row in points[len(points) // 2].jobs["danger_bands"]]
    assert sum(widths) > sum(centre)


@pytest.mark.parametrize("rule", ["envelope", "line"])
def test_plan_holds_at_every_point_of_the_box(rule):
    """The optimiser's plan of an interval case, re-screened as scalar cases at every grid point
    of the box: safe everywhere, and on its binding row within the limit at the worst."""
    for data in (_fleet_data(rule),):
        case = case_from_dict(data)
        result = advisor.optimize(case)
        assert result.plan is not None
        assert not result.plan.empty
        planned = planned_case(case, result).model_dump()
        limit = planned["max_deviation_mhz"]
        worst = 0.0
        for fk, z in _box_points(21):
            scr = advisor.screen(_at(planned, fk, z))
            worst = max(worst, scr.jobs["deviation_mhz"].max(), scr.fleet["deviation_mhz"].max())
            assert scr.fleet["deviation_mhz"].max() <= limit * (1 + 1e-9), (fk, z)
        # the plan used the room the box leaves, and the request did not fit it
        assert worst > 0.5 * limit
        assert not advisor.screen(case).safe


def test_packaged_uncertain_case_plans_safely_over_its_box():
    """cases/uncertain.yaml: the request is unsafe somewhere in the box, the plan safe at every
    grid point."""
    case = advisor.load_case("uncertain")
    assert case.modes[0].uncertain
    assert not advisor.screen(case).safe
    planned = planned_case(case, advisor.optimize(case)).model_dump()
    for fk, z in _box_points(21):
        assert advisor.screen(_at(planned, fk, z)).safe, (fk, z)


# ---- a degenerate interval is the scalar -----------------------------------------------------
def test_degenerate_interval_is_the_scalar_exactly():
    """[a, a] for both fields gives the scalar's screen and plan exactly (same floats)."""
    import pandas as pd

    scalar = _fleet_data("line")
    scalar["modes"][0]["frequency_hz"] = 0.6
    scalar["modes"][0]["damping_ratio"] = 0.03
    degenerate = copy.deepcopy(scalar)
    degenerate["modes"][0]["frequency_hz"] = [0.6, 0.6]
    degenerate["modes"][0]["damping_ratio"] = [0.03, 0.03]
    a, b = advisor.screen(case_from_dict(scalar)), advisor.screen(case_from_dict(degenerate))
    pd.testing.assert_frame_equal(a.jobs, b.jobs, check_exact=True)
    pd.testing.assert_frame_equal(a.fleet, b.fleet, check_exact=True)
    pa, pb = advisor.optimize(case_from_dict(scalar)), advisor.optimize(case_from_dict(degenerate))
    assert pa.objective == pb.objective
    pd.testing.assert_frame_equal(pa.plan, pb.plan, check_exact=True)
    # and a point interval computes at exactly its ends
    fk, z = worst_case_mode([0.3, 0.6, 0.9], 0.6, 0.6, 0.03)
    assert fk.tolist() == [0.6, 0.6, 0.6]
    assert z.tolist() == [0.03] * 3


def test_the_documented_example_runs():
    """The interval example of docs/case-format.md loads, screens unsafe where its midpoint
    alone is safe, and plans safely over a grid of its box."""
    text = (Path(__file__).parents[1] / "docs" / "case-format.md").read_text(encoding="utf-8")
    block = text.split("<!-- uncertain-example -->", 1)[1].split("```yaml", 1)[1]
    data = yaml.safe_load(block.split("```", 1)[0])
    case = case_from_dict(data, "docs/case-format.md")
    assert not advisor.screen(case).safe
    assert advisor.screen(_at(data, 0.62, 0.035)).safe
    planned = planned_case(case, advisor.optimize(case)).model_dump()
    for fk, z in _box_points(11):
        assert advisor.screen(_at(planned, fk, z)).safe, (fk, z)


def test_gain_lower_bound_holds_over_a_band_for_an_uncertain_mode():
    """The optimiser prunes padding cells with the least gain over a band of line frequencies,
    taken at the band's ends; for an uncertain mode that is the worst gain over the box, which
    is unimodal in f (ModalGrid.gain_lower_bound_hz_per_w): on a dense scan of each band, never
    below the bound."""
    grid = Study.from_case(case_from_dict(_fleet_data("envelope"))).grid
    rng = np.random.default_rng(21)
    lo = rng.uniform(0.2, 1.2, 60)
    hi = lo * (1 + rng.uniform(0.0, 0.8, 60))
    bound = grid.gain_lower_bound_hz_per_w(lo, hi, 0, 0)  # (K, 60)
    for i in range(lo.size):
        f = np.linspace(lo[i], hi[i], 2001)
        dense = grid.gain_hz_per_w(f, 0, 0)  # (K, 2001)
        assert np.all(dense >= bound[:, i : i + 1] * (1 - 1e-12)), i
    # and the worst gain peaks at f_lo, at 1 / (2 zeta_lo f_lo) times eq. (5)'s other factors
    f = np.linspace(0.3, 1.0, 7001)
    peak = f[np.argmax(grid.gain_hz_per_w(f, 0, 0)[0])]
    assert abs(peak - F_BOX[0]) <= 1e-4


@pytest.mark.slow  # 18 s on 2 cores: eleven line estimations of a 60 s trace
def test_verify_upper_figure_covers_every_point_of_the_box():
    """advisor verify of a trace against an interval case: its upper figure (the verdict's) is
    at least the upper figure against every scalar case of a grid over the box, and the
    verdict is never safer than the worst point's."""
    from advisor.synth import synthesize
    from advisor.telemetry import Trace
    from advisor.verify import verify

    data = yaml.safe_load(
        (Path(__file__).parents[1] / "cases" / "uncertain.yaml").read_text(encoding="utf-8")
    )
    gpus = data["jobs"][0]["gpus"]
    wave = synthesize(1.6, 0.8, gpus * 600 / 0.9, gpus * 100 / 0.9, 60, 20, seed=5)
    trace = Trace(wave.time_s.to_numpy(), wave.power_w.to_numpy(), "synthetic")
    box = verify(trace, case_from_dict(data), "frontier")
    worst = 0.0
    for fk, z in [(fk, Z_BOX[0]) for fk in _x_grid(*F_BOX, 9)] + [(0.62, Z_BOX[1])]:
        point = verify(trace, _at(data, fk, z), "frontier")
        up = point.modes["deviation_upper_mhz"].to_numpy()
        assert np.all(box.modes["deviation_upper_mhz"].to_numpy() >= up * (1 - 1e-12)), (fk, z)
        fleet = point.fleet["deviation_upper_mhz"].to_numpy()
        assert np.all(box.fleet["deviation_upper_mhz"].to_numpy() >= fleet * (1 - 1e-12))
        worst = max(worst, float(up.max()))
    assert worst > data["max_deviation_mhz"]  # some point of the box is unsafe
    assert set(box.modes["verdict"]) == {"unsafe"}


def test_sample_modes_of_a_box_and_of_none():
    """The samples of an uncertain mode lie in its box at its least damping, hold both ends and
    each line's worst mode; a known mode is its own one sample; no mode gives no sample."""
    grid = Study.from_case(case_from_dict(_fleet_data("envelope"))).grid
    lines = np.array([0.3, 0.6, 0.625, 0.9])
    owner, fk, zeta = grid.sample_modes([0, 1], lines, points=5)
    box = fk[owner == 0]
    assert box.min() == F_BOX[0]
    assert box.max() == F_BOX[1]
    assert np.all(zeta[owner == 0] == Z_BOX[0])
    for f in (0.6, 0.625):  # inside the box: the vertex f sqrt(1 - 2 zeta_lo^2)
        assert np.min(np.abs(box - f * np.sqrt(1 - 2 * Z_BOX[0] ** 2))) < 1e-12
    assert fk[owner == 1].tolist() == [0.3]
    assert zeta[owner == 1].tolist() == [0.08]
    assert [x.size for x in grid.sample_modes([], lines)] == [0, 0, 0]


def test_report_states_the_box_of_an_uncertain_mode():
    """The report's modal table gives an uncertain mode's intervals and the range of its time
    constant 1/(zeta 2 pi f_k) over the box's corners (from 1/(0.05 2 pi 0.66) = 4.82 s to
    1/(0.02 2 pi 0.58) = 13.72 s); a known mode stays a number."""
    from advisor.report import _modal_data

    table = _modal_data(case_from_dict(_fleet_data("envelope")))
    assert table["f_k [Hz]"].tolist() == ["0.58–0.66", 0.3]
    assert table["ζ_k"].tolist() == ["0.02–0.05", 0.08]
    tau = table["time constant [s]"][0]
    assert tau == "4.823–13.72"
    assert table["time constant [s]"][1] == pytest.approx(1 / (0.08 * 2 * np.pi * 0.3), rel=1e-12)


def test_the_time_domain_sentence_says_the_run_is_at_the_midpoint():
    """A run from rest of an uncertain case is at the box's midpoint: its verdict says so, so
    that "within the limit" there is not read as the box's (the screen's is)."""
    from advisor.case import load_case
    from advisor.simulate import simulate, time_domain_check

    check = time_domain_check(simulate(load_case("uncertain")))
    assert check.at_midpoint
    assert "midpoint of the uncertain modes" in check.sentence()
    plain = time_domain_check(simulate(load_case("fleet")))
    assert not plain.at_midpoint
    assert "midpoint" not in plain.sentence()
