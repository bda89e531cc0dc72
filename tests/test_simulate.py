"""Time-domain simulation: the paper's Sec. IV-D and checks against an independent integrator.

Sec. IV-D, resonance (100 000 GPUs, ζ = 0.03, d = 0.8, T = 1/f_k): the exact response crosses
50 mHz at 9.8 s and its steady peak agrees with the analytic 74.8 mHz fundamental (eq. 6) to
within 1 %. The exact ideal-square-wave figure is about 75.2 mHz: the harmonics 2..10 are off
resonance and add 0.4 mHz at the instant of the fundamental's peak. The paper prints 74.4 mHz for
its numerically integrated steady state, 1 % below the exact value, which we take as the error of
its fixed-step integration. At T = 2.5 s the steady peak is 10.1 mHz, below the 11.6 mHz sum of
the fundamental and second harmonic (the two lines do not peak together).

References (none shares code with the package; :mod:`tests.paper_reference`): the steady peaks
from the square wave's Fourier series through the oscillator of eq. (4)
(``steady_peak_fourier_hz``, derivation in its docstring); peaks and crossing times from scipy's
``solve_ivp`` of the two-area swing equations with the paper's Table II numbers
(``two_area_response``); eq. (5) and eq. (6) written out.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from advisor import screen
from advisor.case import case_from_dict, load_case
from advisor.cli import app
from advisor.simulate import simulate, square_wave_switches
from tests import paper_reference as ref

runner = CliRunner()


def ieee39_with(**job) -> dict:
    data = load_case("ieee39").model_dump()
    data["jobs"][0].update(job)
    return data


def z03(result):
    return result.results.set_index("mode").loc["inter-area-z0.03"]


#: The paper's resonant job (Sec. IV-D): 100 000 H100 at d = 0.8, T = 1/f_k, in area 1.
RESONANT = {"area": 1, "power_w": 100_000 * ref.SWING_W, "period_s": 1 / 0.6, "duty": 0.8}


@functools.cache
def reference_crossing_s(phase_s: float = 0.0) -> float:
    """First crossing of 50 mHz by the resonant job from rest, by solve_ivp [s]."""
    job = dict(RESONANT, phase_s=phase_s)
    return ref.two_area_response([job], 30.0, ref.FK_HZ, 0.03, limit_hz=0.050)["crossing_s"]


def test_sec4d_resonant_crossing_and_steady_peak():
    res = simulate(case_from_dict(ieee39_with(iteration_period_s=1 / 0.6)), duration_s=300)
    row = z03(res)
    assert row["crossing_time_s"] == pytest.approx(reference_crossing_s(), abs=1e-6)
    assert round(row["crossing_time_s"], 1) == 9.8  # the paper's figure
    # eq. (6) at the fundamental a_1 = (2/pi) dP sin(pi d): 74.8 mHz
    fundamental_w = 100_000 * ref.line_amplitude_w(1, 0.8)
    eq6_hz = ref.B**2 * fundamental_w * ref.FS_HZ / (8 * math.pi * ref.E_EQ_J * 0.03 * ref.FK_HZ)
    assert row["steady_peak_mhz"] == pytest.approx(eq6_hz * 1e3, rel=0.01)
    # the exact ideal square wave, every harmonic through the oscillator: 75.2 mHz
    exact_hz = ref.steady_peak_fourier_hz(1 / 0.6, 0.8, 100_000, ref.FK_HZ, 0.03)
    assert row["steady_peak_mhz"] == pytest.approx(exact_hz * 1e3, rel=1e-5)
    assert round(exact_hz * 1e3, 1) == 75.2


def test_sec4d_crossing_depends_on_the_starting_phase():
    # starting in the communication phase (issue 4): the mean arrives later, 10.1 s
    t = 1 / 0.6
    res = simulate(case_from_dict(ieee39_with(iteration_period_s=t, phase_s=0.8 * t)), 300)
    expected = reference_crossing_s(0.8 * t)
    assert z03(res)["crossing_time_s"] == pytest.approx(expected, abs=1e-6)
    assert expected > reference_crossing_s() + 0.2


def test_sec4d_off_resonance_steady_peak():
    res = simulate(case_from_dict(ieee39_with(iteration_period_s=2.5)), duration_s=400)
    row = z03(res)
    exact_hz = ref.steady_peak_fourier_hz(2.5, 0.8, 100_000, ref.FK_HZ, 0.03)
    assert row["steady_peak_mhz"] == pytest.approx(exact_hz * 1e3, rel=1e-5)  # 10.1 mHz
    # the fundamental and second harmonic from the paper's lines and eq. (5): 11.6 mHz together
    two_lines_hz = 100_000 * ref.per_gpu_lines_hz(2.5, 0.8, 2, ref.FK_HZ, 0.03).sum()
    assert row["steady_peak_mhz"] < two_lines_hz * 1e3
    assert math.isnan(row["crossing_time_s"])
    assert row["startup_overshoot"] > 1.0  # the start-up beats above the steady state


@settings(max_examples=8, deadline=None)
@given(st.floats(1.2, 6.0), st.floats(0.2, 0.9), st.floats(1.2, 6.0), st.floats(0.2, 0.9))
def test_two_jobs_agree_with_solve_ivp(t1, d1, t2, d2):
    data = ieee39_with(iteration_period_s=t1, duty=d1)
    data["modes"] = data["modes"][:1]
    data["sites"]["other"] = {"area": "new_york", "efficiency": 0.9}
    data["jobs"].append(
        {"name": "b", "site": "other", "gpus": 80_000, "iteration_period_s": t2, "duty": d2}
    )
    case = case_from_dict(data)
    res = simulate(case, duration_s=60).results.iloc[0]
    # the same two jobs in the two-area swing equations (paper Table II), by solve_ivp
    jobs = [
        {"area": 1, "power_w": 100_000 * ref.SWING_W, "period_s": t1, "duty": d1},
        {"area": 2, "power_w": 80_000 * ref.SWING_W, "period_s": t2, "duty": d2},
    ]
    expected = ref.two_area_response(jobs, 60.0, ref.FK_HZ, 0.03)
    assert res["peak_mhz"] == pytest.approx(expected["peak_hz"][0] * 1e3, rel=1e-6)
    assert res["steady_peak_mhz"] == pytest.approx(expected["steady_peak_hz"][0] * 1e3, rel=1e-6)


@settings(max_examples=20, deadline=None)
@given(st.floats(1.0, 10.0), st.floats(0.05, 0.95), st.floats(0.02, 0.2))
def test_steady_peak_never_exceeds_the_envelope(period, duty, zeta):
    # the envelope of the first N = 1000 lines, plus a bound of the rest: for n f >> f_k the
    # gain is at most 2 C / (n f) with C = |b_a b_o| f_s / (4π E_eq), and a_n <= (2/π) ΔP / n,
    # so the lines beyond N add at most (4/π) ΔP C / (f N)
    n_max = 1000
    data = ieee39_with(iteration_period_s=period, duty=duty)
    data["modes"] = [dict(data["modes"][0], damping_ratio=zeta)]
    data["rule"] = "envelope"
    data["harmonics"] = n_max
    case = case_from_dict(data)
    envelope_mhz = screen(case).jobs.iloc[0]["deviation_mhz"]
    c = ref.B**2 * ref.FS_HZ / (4 * math.pi * ref.E_EQ_J)  # paper Table II
    swing = 100_000 * ref.SWING_W
    tail_mhz = 4 / math.pi * swing * c / ((1 / period) * n_max) * 1e3
    steady = simulate(case, duration_s=max(200.0, 12 / (zeta * 2 * math.pi * 0.6))).results
    assert steady.iloc[0]["steady_peak_mhz"] <= envelope_mhz + tail_mhz


def test_job_before_its_start_draws_only_its_floor():
    res = simulate(case_from_dict(ieee39_with(start_s=50.0)), duration_s=49.0)
    assert res.results["peak_mhz"].max() == 0.0
    late = simulate(case_from_dict(ieee39_with(start_s=50.0)), duration_s=300)
    # time-invariant: the crossing from rest at t = 0, shifted by the start
    assert z03(late)["crossing_time_s"] == pytest.approx(50 + reference_crossing_s(), abs=1e-6)


def test_switches_of_a_square_wave():
    t, level = square_wave_switches(2.0, 0.75, 1.0, 0.0, 6.0)
    assert t.tolist() == pytest.approx([1.0, 2.5, 3.0, 4.5, 5.0])
    assert level.tolist() == [1, 0, 1, 0, 1]
    t, level = square_wave_switches(2.0, 0.75, 0.0, 1.6, 3.0)  # starts idle, 0.4 s to go
    assert t.tolist() == pytest.approx([0.0, 0.4, 1.9, 2.4])
    assert level.tolist() == [0, 1, 0, 1]


def test_cli_json_contract():
    res = runner.invoke(app, ["simulate", "--format", "json", "--duration", "60"])
    assert res.exit_code == 0, res.output
    import json

    out = json.loads(res.stdout)
    assert len(out["results"]) == 3
    for row in out["results"]:
        assert {
            "mode",
            "area",
            "peak_mhz",
            "steady_peak_mhz",
            "crossing_time_s",
            "startup_overshoot",
        } <= set(row)


def test_simulating_the_plan_stays_within_the_limit_in_steady_state():
    res = simulate("fleet", plan=True, duration_s=400)
    limit = load_case("fleet").max_deviation_mhz
    assert (res.results["steady_peak_mhz"] <= limit).all()


def test_a_sinusoid_reproduces_eq5():
    # a single sinusoidal injection P sin(2π f t), as a piecewise-linear input of 4 000 points
    # per period (interpolation error ~ (2π/4000)²/8 = 3e-7, filtered further by the mode):
    # the steady speed amplitude gives eq. (5) to 1e-6
    from advisor.simulate import modal_speed

    fk, zeta, f, e_eq, b, p = 0.6, 0.05, 0.45, 18e9, 0.64, 25e6
    wk = 2 * math.pi * fk
    gain = 2 * math.pi * 60 / (2 * e_eq)
    end = 160.0
    t = np.linspace(0.0, end, int(end * f * 4000) + 1)
    force = gain * b * p * np.sin(2 * math.pi * f * t)
    slope = np.diff(force) / np.diff(t)
    times, speed, _ = modal_speed(t[:-1], force[:-1], slope, t[-1], wk, zeta)
    steady = np.abs(speed[times >= 0.75 * end]).max()
    simulated = b * steady / (2 * math.pi)
    expected = float(ref.modal_gain_hz_per_w(f, fk, zeta, e_eq, b, b) * p)  # eq. (5)
    assert simulated == pytest.approx(expected, rel=1e-6)


def test_non_ideal_forcing_lowers_the_response():
    case = case_from_dict(ieee39_with(iteration_period_s=1 / 0.6))
    ideal = z03(simulate(case, duration_s=300))["steady_peak_mhz"]
    # communication-phase power above idle scales every line by (TDP - P_comm)/(TDP - P_idle)
    comm = z03(simulate(case, duration_s=300, comm_power_w=250.0))["steady_peak_mhz"]
    assert comm == pytest.approx(ideal * (700 - 250) / (700 - 100), rel=1e-9)
    # a transition ramp of t_r multiplies harmonic n by sinc(n t_r / T): the fundamental, on
    # resonance, dominates, and the ideal square wave is the upper bound
    t_r, period = 0.2, 1 / 0.6
    ramped = z03(simulate(case, duration_s=300, ramp_s=t_r))["steady_peak_mhz"]
    assert ramped < ideal
    assert ramped == pytest.approx(ideal * np.sinc(t_r / period), rel=0.01)
    with pytest.raises(ValueError, match="ramp_s"):
        simulate(case, duration_s=10, ramp_s=0.5)  # longer than the 0.33 s communication phase


def test_soft_start_delays_the_crossing_and_keeps_the_steady_state():
    case = case_from_dict(ieee39_with(iteration_period_s=1 / 0.6))
    hard = z03(simulate(case, duration_s=300))
    soft = z03(simulate(case, duration_s=300, soft_start_s=30.0))
    assert soft["crossing_time_s"] > hard["crossing_time_s"] + 5
    assert soft["steady_peak_mhz"] == pytest.approx(hard["steady_peak_mhz"], rel=1e-6)


def test_startup_transient_is_flagged_with_what_a_soft_start_removes():
    # off resonance at T = 1.75 s the start-up beats above the steady state; at a size where the
    # steady state passes and the start-up does not, the row is flagged and re-run soft
    case0 = case_from_dict(ieee39_with(iteration_period_s=1.75))
    r0 = z03(simulate(case0, duration_s=300))
    gpus = int(100_000 * 50.0 / (0.5 * (r0["peak_mhz"] + r0["steady_peak_mhz"])))
    case = case_from_dict(ieee39_with(iteration_period_s=1.75, gpus=gpus))
    row = z03(simulate(case, duration_s=300))
    assert row["steady_peak_mhz"] <= 50.0 < row["peak_mhz"]
    assert bool(row["startup_violation"])
    assert row["soft_start_peak_mhz"] < row["peak_mhz"]
    assert row["soft_start_s"] > 0


def test_cli_plot_option(tmp_path):
    out = tmp_path / "resp.png"
    res = runner.invoke(app, ["simulate", "ieee39", "--duration", "30", "--plot", str(out)])
    assert res.exit_code == 0, res.output
    assert out.read_bytes().startswith(b"\x89PNG")
    bad = runner.invoke(app, ["simulate", "ieee39", "--plot", str(tmp_path / "x.pdf")])
    assert bad.exit_code == 2


def zero_margin_startup_case(**job):
    """The paper's two-area case under the envelope rule at a 40 mHz limit, its job at
    T = 1.75 s (just above the resonant 1/0.6 = 1.667 s, outside the danger band) and sized at
    the floor of its N* under the rule: zero margin in steady state.

    The envelope bounds the periodic response whatever the phases of the lines, so the steady
    state stays within the limit; from rest the job beats against the mode (by up to about
    1.6x just outside a danger band, README "What the screen assumes"), so its start-up
    crosses the limit (issue 13, item 3)."""
    from tests.conftest import two_area_data

    data = two_area_data(rule="envelope", max_deviation_mhz=40.0)
    data["jobs"][0].update(iteration_period_s=1.75, **job)
    if "gpus" not in job:
        row = screen(case_from_dict(data)).jobs.iloc[0]
        data["jobs"][0]["gpus"] = math.floor(row["n_star_harmonic"])
    return case_from_dict(data)


#: The shortest soft start that keeps this case within the limit, computed by bisection on the
#: simulation (issue 18, item 4; checked against the closed-form response in
#: tests/test_startup_remedies.py): 21 s, where five time constants (45 s) were tried before.
SOFT_START_S = 21.0


def test_a_zero_margin_start_from_rest_is_a_violation_with_its_soft_start():
    from advisor.simulate import time_domain_check

    case = zero_margin_startup_case()
    assert screen(case).safe
    sim = simulate(case)
    check = time_domain_check(sim)
    row = sim.results.iloc[0]
    assert row["steady_peak_mhz"] <= 40.0 < row["peak_mhz"]
    assert check.exceeds
    assert check.startup_exceeds
    assert not check.steady_exceeds
    assert check.soft_start_s == SOFT_START_S
    # the soft start it names does what it says: the same case ramped in over 21 s stays within
    soft = simulate(case, soft_start_s=SOFT_START_S).results.iloc[0]
    assert soft["peak_mhz"] <= 40.0
    assert check.soft_start_suffices
    assert check.soft_start_peak_mhz == pytest.approx(soft["peak_mhz"], rel=1e-9)
    text = check.sentence()
    assert text.startswith("steady state within the limit; start-up from rest exceeds it")
    assert f"{row['peak_mhz']:.2f} mHz against 40 mHz" in text
    assert f"first at {row['crossing_time_s']:.1f} s" in text
    assert "unless every job is started with a soft start over 21 s" in text


def test_a_soft_start_too_short_says_so_and_names_another_change():
    from advisor.simulate import time_domain_check

    case = zero_margin_startup_case()
    check = time_domain_check(simulate(case, soft_start_check_s=3.0))
    assert check.startup_exceeds
    assert not check.soft_start_suffices
    text = check.sentence()
    assert "a soft start over 3 s is not enough" in text
    share = check.size_share
    assert f"no more than {100 * share:.1f} % of its GPUs" in text
    # the other change it names holds: the response is linear in the size, so the job at that
    # share of its GPUs stays within the limit from rest (and one percent more does not)
    n = case.jobs[0].gpus
    smaller = zero_margin_startup_case(gpus=math.floor(share * n))
    assert simulate(smaller).results.iloc[0]["peak_mhz"] <= 40.0
    larger = zero_margin_startup_case(gpus=math.ceil((share + 0.01) * n))
    assert simulate(larger).results.iloc[0]["peak_mhz"] > 40.0


def test_simulate_command_names_the_start_up_violation_and_its_soft_start(tmp_path):
    import yaml

    path = tmp_path / "startup.yaml"
    path.write_text(yaml.safe_dump(zero_margin_startup_case().model_dump(exclude_none=True)))
    res = runner.invoke(app, ["simulate", str(path)])
    assert res.exit_code == 0, res.output
    out = " ".join(res.output.split())
    assert "TIME DOMAIN: as requested, steady state within the limit; start-up from rest" in out
    assert "soft start over 21 s" in out
    # the paper's case on resonance exceeds in steady state (75.2 mHz, Sec. IV-D): no soft start
    steady = " ".join(runner.invoke(app, ["simulate", "ieee39"]).output.split())
    assert "TIME DOMAIN: as requested, the simulated steady state exceeds the limit" in steady
    assert "soft start" not in steady


def test_the_steady_bound_adds_each_jobs_own_steady_peak():
    # a new-user trial: with unsynchronised jobs the last quarter of one run is not the steady
    # state (the fleet plan's 22.1 mHz became 26.4 mHz over 600 s) and the "start-up overshoot"
    # was their beating. The steady state is bounded by each job's own periodic peak, added
    # (the triangle inequality; the supremum where the periods are incommensurate): the
    # reference is each job's peak from its Fourier series (tests/paper_reference.py)
    from advisor.simulate import time_domain_check
    from tests.conftest import two_area_data

    data = two_area_data()
    job = data["jobs"][0]
    data["jobs"] = [
        dict(job, name="a", gpus=20_000, iteration_period_s=1.70),
        dict(job, name="b", gpus=20_000, iteration_period_s=1.62),
    ]
    data["max_deviation_mhz"] = 24.0
    case = case_from_dict(data)
    res = simulate(case)
    row = res.results.iloc[0]
    each = [ref.steady_peak_fourier_hz(t, 0.8, 20_000, 0.6, 0.03) * 1e3 for t in (1.70, 1.62)]
    assert row["steady_bound_mhz"] == pytest.approx(sum(each), rel=1e-4)  # 12.80 + 11.56 mHz
    assert row["peak_mhz"] < 24.0 < row["steady_bound_mhz"]  # this run stays within, the bound not
    assert not row["startup_violation"]
    check = time_domain_check(res)
    assert check.exceeds
    assert check.steady_exceeds
    assert "when their phases align" in check.sentence()
    assert check.size_share == math.floor(1000 * 24.0 / row["steady_bound_mhz"]) / 1000
    # one job: its bound is its own steady peak
    alone = simulate(case_from_dict(dict(data, jobs=data["jobs"][:1]))).results.iloc[0]
    assert alone["steady_bound_mhz"] == alone["steady_peak_mhz"]
    assert alone["steady_bound_mhz"] == pytest.approx(each[0], rel=1e-4)
