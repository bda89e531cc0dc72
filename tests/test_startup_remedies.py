r"""Start-up from rest, its computed remedies, stops, and ``optimize --startup`` (issue 18, item 4).

The exact reference is the closed-form response of the paper's two-area mode (eq. 4,
``eq:swing_forced``), written out here from the swing equation and sharing no code with the
package:

.. math::

    \ddot\delta + 2\sigma\dot\delta + \omega_k^2\delta = g\,\Delta P(t), \qquad
    g = \frac{\omega_s b}{2E_\mathrm{eq}}, \quad \sigma = \zeta\omega_k, \quad
    \omega_d = \omega_k\sqrt{1 - \zeta^2},

observed as :math:`\Delta f = b\dot\delta/(2\pi)` (job and observer both in area 1,
:math:`b = E_2/(E_1 + E_2)`). From rest, a unit step of the forcing at 0 gives
:math:`\delta = (1 - e^{-\sigma t}(\cos\omega_d t
+ \tfrac{\sigma}{\omega_d}\sin\omega_d t))/\omega_k^2`, so
:math:`\dot\delta = e^{-\sigma t}\sin(\omega_d t)/\omega_d` (using
:math:`\sigma^2 + \omega_d^2 = \omega_k^2`); a unit ramp :math:`t\,H(t)` is the step's integral, so
its speed is the step's displacement. The system is linear and time-invariant, so a square wave
switched on at :math:`t_0` (jumps :math:`\pm P` at its edges), a soft start (cycle c's jumps
scaled by :math:`\min(1, (c+1)T/S)`), a stagger (each job's edges shifted) and a stop (a jump
of minus the level at the stop) are sums of shifted steps (ramps for ramped edges), evaluated
here on a dense grid (the sampled maximum is below the true one by at most
:math:`(\omega_k \Delta t)^2/2 \approx 3\times10^{-5}` of it at :math:`\Delta t` = 2 ms).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from advisor import screen
from advisor.case import case_from_dict
from advisor.cli import app
from advisor.simulate import simulate, time_domain_check
from tests import paper_reference as ref
from tests.conftest import two_area_data

runner = CliRunner()

FK_HZ, ZETA, LIMIT_MHZ, PERIOD_S, DUTY = 0.6, 0.03, 40.0, 1.75, 0.8
WK = 2 * math.pi * FK_HZ
SIGMA = ZETA * WK
WD = WK * math.sqrt(1 - ZETA**2)
GAIN = 2 * math.pi * ref.FS_HZ * ref.B / (2 * ref.E_EQ_J)  # [rad/s² per W]
DT_S = 0.002
#: Relative shortfall of a maximum sampled every DT_S below the true one, (ω_k Δt)²/2, doubled.
SAMPLED = (WK * DT_S) ** 2


def step_speed(tau):
    """:math:`\\dot\\delta` after a unit step of the forcing at tau = 0, from rest [rad/s]."""
    tau = np.maximum(tau, 0.0)
    return np.exp(-SIGMA * tau) * np.sin(WD * tau) / WD


def ramp_speed(tau):
    """:math:`\\dot\\delta` after a unit ramp of the forcing from tau = 0, from rest [rad/s]."""
    tau = np.maximum(tau, 0.0)
    e = np.exp(-SIGMA * tau)
    return (1 - e * (np.cos(WD * tau) + SIGMA / WD * np.sin(WD * tau))) / WK**2


def job_jumps(
    gpus, start_s, end_s, soft_s=0.0, phase_s=0.0, stop_s=math.inf, period_s=PERIOD_S, duty=DUTY
):
    """A square-wave job's jumps of power [(t, ΔP W)]: on at the start of each compute phase,
    off at its end; a soft start scales cycle c by min(1, (c+1)T/S); a stop at ``stop_s``
    removes the level it has then."""
    swing = gpus * ref.SWING_W
    out, level = [], 0.0
    cycle0 = start_s - phase_s % period_s
    c = 0
    while cycle0 + c * period_s < min(end_s, stop_s):
        a = swing * (min(1.0, (c + 1) * period_s / soft_s) if soft_s > 0 else 1.0)
        on, off = max(cycle0 + c * period_s, start_s), cycle0 + c * period_s + duty * period_s
        for t, dp in ((on, a), (off, -a)):
            if start_s <= t < min(end_s, stop_s) and (dp < 0 or on < off):
                out.append((t, dp))
                level += dp
        c += 1
    if stop_s < end_s and abs(level) > 0:
        out.append((stop_s, -level))
    return out


def deviation_mhz(times, jumps, ramps=()):
    """Δf at area 1 [mHz] from the forcing's jumps [(t, W)] and slope changes [(t, W/s)]."""
    v = np.zeros_like(times)
    for t0, dp in jumps:
        v += dp * step_speed(times - t0)
    for t0, dr in ramps:
        v += dr * ramp_speed(times - t0)
    return ref.B * GAIN * v / (2 * math.pi) * 1e3


def peak_mhz(jumps, end_s):
    times = np.arange(0.0, end_s, DT_S)
    return float(np.abs(deviation_mhz(times, jumps)).max())


def zero_margin_data(**job):
    """The paper's two-area case, envelope rule, 40 mHz, its job at T = 1.75 s (outside the
    danger band around the resonant 1.667 s), sized at the floor of its N* under the rule:
    zero margin in steady state (as tests/test_simulate.py builds it)."""
    data = two_area_data(rule="envelope", max_deviation_mhz=LIMIT_MHZ)
    data["jobs"][0].update(iteration_period_s=PERIOD_S, **job)
    if "gpus" not in job:
        row = screen(case_from_dict(data)).jobs.iloc[0]
        data["jobs"][0]["gpus"] = math.floor(row["n_star_harmonic"])
    return data


def two_job_data(share=0.49, **top):
    """Two copies of the zero-margin job at ``share`` of its size each, at one site."""
    data = zero_margin_data()
    job = data["jobs"][0]
    n = round(share * job["gpus"])
    data["jobs"] = [dict(job, name="a", gpus=n), dict(job, name="b", gpus=n)]
    data.update(top)
    return data


# ---- item 1: start-up from rest, the exact reference ----------------------------------------
def test_the_start_from_rest_is_the_closed_form_step_response():
    case = case_from_dict(zero_margin_data())
    n = case.jobs[0].gpus
    sim = simulate(case, duration_s=60.0)
    times = np.arange(0.0, 60.0, DT_S)
    exact = deviation_mhz(times, job_jumps(n, 0.0, 60.0))
    got = sim.deviation_mhz("inter-area", "area1", times)
    assert np.max(np.abs(got - exact)) <= 1e-9 * np.max(np.abs(exact))
    peak = sim.results.iloc[0]["peak_mhz"]
    assert np.max(np.abs(exact)) <= peak <= np.max(np.abs(exact)) * (1 + SAMPLED)


def test_a_ramped_edge_is_the_closed_form_ramp_response():
    """Edges ramped over 0.1 s: each edge a slope +P/0.1 s, cancelled 0.1 s later."""
    case = case_from_dict(zero_margin_data())
    swing = case.jobs[0].gpus * ref.SWING_W
    r = 0.1
    ramps = []
    for t0, dp in job_jumps(case.jobs[0].gpus, 0.0, 30.0):
        ramps += [(t0, dp / r), (t0 + r, -dp / r)]
    sim = simulate(case, duration_s=30.0, ramp_s=r)
    times = np.arange(0.0, 29.5, DT_S)
    exact = deviation_mhz(times, (), ramps)
    got = sim.deviation_mhz("inter-area", "area1", times)
    assert swing > 0
    assert np.max(np.abs(got - exact)) <= 1e-8 * np.max(np.abs(exact))


def test_steady_state_within_the_limit_and_the_start_up_over_it_just_outside_the_band():
    case = case_from_dict(zero_margin_data())
    scr = screen(case)
    assert scr.safe  # the steady screen passes, at zero margin
    bands = scr.jobs.iloc[0]["danger_bands"]
    assert not any(lo <= PERIOD_S <= hi for lo, hi in bands)  # outside every danger band
    steady = ref.steady_peak_fourier_hz(PERIOD_S, DUTY, case.jobs[0].gpus, FK_HZ, ZETA) * 1e3
    start = peak_mhz(job_jumps(case.jobs[0].gpus, 0.0, 120.0), 120.0)
    assert steady <= LIMIT_MHZ < start  # 37.90 mHz steady, 42.36 mHz from rest
    check = time_domain_check(simulate(case))
    assert check.startup_exceeds
    assert not check.steady_exceeds
    assert check.peak_mhz == pytest.approx(start, rel=SAMPLED)


def test_the_soft_start_is_the_shortest_the_closed_form_allows():
    """The soft start stated is computed: within the limit at it, over it 0.1 s shorter (the
    old check tried five time constants, 45 s, of which 44.9 s holds as well)."""
    case = case_from_dict(zero_margin_data())
    check = time_domain_check(simulate(case))
    s = check.soft_start_s
    n = case.jobs[0].gpus
    end = 150.0 + s
    at = peak_mhz(job_jumps(n, 0.0, end, soft_s=s), end)
    shorter = peak_mhz(job_jumps(n, 0.0, end, soft_s=s - 0.1), end)
    assert at <= LIMIT_MHZ < shorter
    assert check.soft_start_suffices
    assert check.soft_start_peak_mhz == pytest.approx(at, rel=SAMPLED)
    assert f"a soft start over {s:g} s" in check.sentence()
    assert 0 < s < 45.0


@pytest.mark.slow  # 10-40 s: the stagger's bisection at eight phases, and the closed form
def test_the_stagger_is_the_shortest_the_closed_form_allows_at_every_phase():
    """Two jobs at 49 % of the zero-margin size each: together from rest 41.5 mHz; started a
    stagger s apart (the second at each of eight phases of its cycle) within the limit, and at
    s - 0.1 s over it at some phase."""
    case = case_from_dict(two_job_data())
    check = time_domain_check(simulate(case))
    n = case.jobs[0].gpus
    together = peak_mhz(job_jumps(n, 0, 150) + job_jumps(n, 0, 150), 150)
    assert together > LIMIT_MHZ
    assert check.stagger_suffices
    s = check.stagger_s

    def worst(stagger):
        end = 120.0 + stagger
        return max(
            peak_mhz(
                job_jumps(n, 0, end) + job_jumps(n, stagger, end, phase_s=m / 8 * PERIOD_S), end
            )
            for m in range(8)
        )

    assert worst(s) <= LIMIT_MHZ < worst(s - 0.1)
    assert check.stagger_peak_mhz == pytest.approx(worst(s), rel=SAMPLED)
    assert f"start the jobs {s:g} s apart" in check.remedy()


def test_the_case_stagger_is_simulated_and_checked_against_the_jobs_together():
    case = case_from_dict(two_job_data(startup={"stagger_s": 75.0}))
    sim = simulate(case)
    n = case.jobs[0].gpus
    end = sim.duration_s
    exact = peak_mhz(job_jumps(n, 0, end) + job_jumps(n, 75.0, end), end)
    assert sim.results.iloc[0]["peak_mhz"] == pytest.approx(exact, rel=SAMPLED)
    assert exact <= LIMIT_MHZ
    assert not time_domain_check(sim).exceeds


@pytest.mark.parametrize(
    ("startup", "field"),
    [({"stagger_s": -1.0}, "startup.stagger_s"), ({"stagger": 1.0}, "startup.stagger")],
)
def test_a_bad_stagger_is_a_case_error(tmp_path, startup, field):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(two_job_data(startup=startup)))
    res = runner.invoke(app, ["simulate", str(path)])
    assert res.exit_code == 2
    assert field in res.output
    assert "Traceback" not in res.output


def test_the_plan_carries_the_soft_start_with_its_cost_in_throughput():
    """The plan at the zero-margin size from rest: the soft start row, its length computed, its
    cost the GPU-hours not computed while ramping. A ramp over S = m T (21 s = 12 periods of
    1.75 s) runs cycle c at (c+1)/m of the swing, so it loses T Σ (1 - (c+1)/m) = T (m-1)/2 =
    9.625 s of full compute per start; at one start a day the throughput falls by 9.625/86400
    of the plan's."""
    from advisor.optimizer import optimize

    data = zero_margin_data()
    data["jobs"][0].update(gpus=100_000, min_gpus=10_000)
    case = case_from_dict(data)
    res = optimize(case)
    n = int(res.plan["n_gpu"].iloc[0])
    soft = res.instructions[res.instructions["action"] == "soft start"].iloc[0]
    s = res.time_domain["soft_start_s"]
    m = s / PERIOD_S
    assert m == pytest.approx(round(m), abs=1e-9)  # a whole number of periods here
    lost = PERIOD_S * (round(m) - 1) / 2
    assert soft["throughput_change"] == pytest.approx(
        n / 100_000 * (1 - lost / 86_400) - 1, abs=1e-12
    )
    assert f"{n * lost / 3600:,.1f} GPU-h per start" in soft["detail"]
    assert res.time_domain["startup"]["together_peak_mhz"] > LIMIT_MHZ


def test_a_two_job_plan_carries_the_stagger_beside_the_soft_start():
    from advisor.optimizer import optimize

    res = optimize(case_from_dict(two_job_data()))
    acts = res.instructions[res.instructions["job"] == "b"]["action"].tolist()
    assert "soft start" in acts
    assert "stagger start" in acts
    row = res.instructions[res.instructions["action"] == "stagger start"].iloc[0]
    s = res.time_domain["stagger_s"]
    assert f"start {s:g} s after a" in row["detail"]
    # job b waits s seconds at its planned size; at one start a day
    n = int(res.plan["n_gpu"].iloc[1])
    assert row["throughput_change"] == pytest.approx(
        n / res.case.jobs[1].gpus * (1 - s / 86_400) - 1, abs=1e-12
    )
    # the soft start loses fewer GPU-hours here (about half of 15 s per job against 69 s)
    assert not bool(row["recommended"])


# ---- item 2: stops ---------------------------------------------------------------------------
def test_a_stop_in_steady_state_is_the_closed_form_transient():
    """The zero-margin job stopped at once after ten time constants: from the stop on, the
    closed form of its jumps with one more, minus its level, at the stop; the steady state
    within the limit and the stop over it (the mean load gone in a step)."""
    from advisor.simulate import stop_check

    case = case_from_dict(zero_margin_data())
    n = case.jobs[0].gpus
    table = stop_check(case)
    row = table.iloc[0]
    stop, end = row["stop_s"], 1.5 * row["stop_s"]
    assert stop >= 10 / SIGMA  # steady state: the start's transient below e^-10
    times = np.arange(stop, end, DT_S)
    exact = np.abs(deviation_mhz(times, job_jumps(n, 0.0, end, stop_s=stop))).max()
    assert exact <= row["peak_mhz"] <= exact * (1 + SAMPLED)
    assert row["before_peak_mhz"] <= LIMIT_MHZ < row["peak_mhz"]
    assert bool(row["exceeds"])


@pytest.mark.parametrize(
    "data",
    [zero_margin_data, pytest.param(two_job_data, marks=pytest.mark.slow)],
    ids=["one", "two"],
)
def test_the_stop_bound_holds_at_every_instant_of_the_cycle(data):
    """The peak after a stop moves with the instant (27.4 to 44.8 mHz over the zero-margin
    job's cycle): the bound stays above the closed form at 16 instants of the cycle, within
    10 % of their largest (the free oscillation's envelope over its first swing)."""
    from advisor.simulate import stop_check

    case = case_from_dict(data())
    table = stop_check(case).set_index("job")
    n = [j.gpus for j in case.jobs]
    name = case.jobs[0].name
    stop0 = table.loc[name, "stop_s"]
    worst = 0.0
    for m in range(16):
        stop = stop0 + m * PERIOD_S / 16
        end = stop + 40.0
        jumps = job_jumps(n[0], 0.0, end, stop_s=stop)
        if len(n) > 1:
            jumps += job_jumps(n[1], 0.0, end)
        times = np.arange(stop, end, DT_S)
        worst = max(worst, float(np.abs(deviation_mhz(times, jumps)).max()))
    bound = table.loc[name, "bound_mhz"]
    assert worst <= bound <= 1.1 * worst
    assert bound > table.loc[name, "peak_mhz"]  # above the one instant simulated


def test_the_stop_of_one_of_two_jobs_is_the_closed_form_transient():
    from advisor.simulate import stop_check

    case = case_from_dict(two_job_data(startup={"stagger_s": 75.0}))
    n = case.jobs[0].gpus
    table = stop_check(case).set_index("job")
    for name in ("a", "b"):
        stop = table.loc[name, "stop_s"]
        end = 1.0 * stop + 0.5 * (stop - 75.0)
        a = job_jumps(n, 0.0, end, stop_s=stop if name == "a" else math.inf)
        b = job_jumps(n, 75.0, end, stop_s=stop if name == "b" else math.inf)
        times = np.arange(stop, end, DT_S)
        exact = np.abs(deviation_mhz(times, a + b)).max()
        assert exact <= table.loc[name, "peak_mhz"] <= exact * (1 + SAMPLED)


def test_the_plan_reports_each_stop_beside_its_start_up(tmp_path):
    from advisor.optimizer import optimize
    from advisor.simulate import stop_check, stops_summary

    data = zero_margin_data()
    data["jobs"][0].update(gpus=100_000, min_gpus=10_000)
    res = optimize(case_from_dict(data))
    stops = res.time_domain["stops"]
    assert [x["job"] for x in stops] == ["job"]
    from advisor.simulate import planned_case

    assert stops == stops_summary(stop_check(planned_case(res.case, res)))
    assert stops[0]["exceeds"]
    assert any("stopping at once" in n for n in res.notes)
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    out = " ".join(runner.invoke(app, ["optimize", str(path)]).output.split())
    assert f"stops at once (most after, mHz): job {stops[0]['bound_mhz']:.2f}" in out


@pytest.mark.slow  # a whole report (7 s); the JSON and terminal forms are in the default run
def test_the_report_shows_the_start_up_its_remedies_and_the_stops(tmp_path):
    import html

    from advisor.report import report

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(two_job_data()))
    page = html.unescape((report(path, tmp_path / "r", plan=True) / "report.html").read_text())
    assert "Start-up and stops of the plan" in page
    assert "with every job starting together at" in page
    assert "the shortest soft start within the limit is" in page
    assert "the shortest start stagger within the limit is" in page
    assert "peak after the stop [mHz]" in page
    assert "most after a stop at any instant [mHz]" in page


# ---- item 3: optimize --startup ----------------------------------------------------------------
def test_the_mean_step_peak_is_the_step_response_maximum():
    from advisor.optimizer.startup import step_peak_s

    tau = np.arange(0.0, 20.0, 1e-5)
    sampled = np.max(step_speed(tau))
    assert float(step_peak_s(FK_HZ, ZETA)) == pytest.approx(sampled, rel=1e-9)


def test_the_line_factor_bounds_a_line_switched_on_at_every_phase():
    r"""A line a cos(ωt + ψ) switched on at 0 from rest: its speed, steady plus free, sampled
    over ψ and t, stays below V (1 + s_max/ω), and the free part's largest amplitude over ψ is
    s_max Y (the bound of the free oscillation is attained)."""
    from advisor.optimizer.startup import line_transient_factor

    tau = np.arange(0.0, 60.0, 0.002)[:, None]
    psi = np.linspace(0.0, 2 * np.pi, 73)[None, :]
    for f in (0.3, 0.55, 0.6, 0.62, 1 / 1.75, 1.2, 3.0):
        w = 2 * math.pi * f
        d = complex(WK**2 - w**2, 2 * ZETA * WK * w)
        y_amp = 1.0 / abs(d)  # unit forcing amplitude
        phase = np.angle(1.0 / d)
        # steady: y = Y cos(ωt + ψ + phase); the free part starts at minus it
        y0 = -y_amp * np.cos(psi + phase)
        v0 = y_amp * w * np.sin(psi + phase)
        free = np.exp(-SIGMA * tau) * (
            v0 * np.cos(WD * tau) - (WK**2 * y0 + SIGMA * v0) / WD * np.sin(WD * tau)
        )
        steady = -w * y_amp * np.sin(w * tau + psi + phase)
        worst = np.abs(steady + free).max()
        factor = float(line_transient_factor(f, FK_HZ, ZETA))
        assert worst <= factor * w * y_amp
        amp = np.sqrt(v0**2 + ((WK**2 * y0 + SIGMA * v0) / WD) ** 2).max()
        assert amp == pytest.approx((factor - 1) * w * y_amp, rel=1e-3)


@pytest.mark.parametrize("period_s", [1.2, 1.5, 1 / 0.6, 1.75, 2.5, 4.0])
def test_the_start_up_coefficient_bounds_the_closed_form_start_from_rest(period_s):
    from advisor.coefficients import Study
    from advisor.optimizer.startup import startup_coefficients_hz

    data = zero_margin_data(gpus=10_000)
    data["jobs"][0].update(iteration_period_s=period_s)
    case = case_from_dict(data)
    c = startup_coefficients_hz(Study.from_case(case), np.array([0]), [period_s], [DUTY])
    bound = float(c[0, 0, 0]) * 10_000 * 1e3
    for phase in (0.0, 0.3 * period_s, 0.85 * period_s):
        exact = peak_mhz(job_jumps(10_000, 0.0, 150.0, phase_s=phase, period_s=period_s), 150.0)
        assert exact <= bound


def _fleet_request():
    """Two jobs at 60 % of the zero-margin size each (120 % together), of which 10 % must
    run: the plan cuts them to the steady limit, and from rest that overshoots."""
    data = two_job_data(share=0.6)
    for job in data["jobs"]:
        job["min_gpus"] = job["gpus"] // 10
    return data


def test_the_startup_plan_stays_within_the_limit_from_rest_and_the_plain_one_does_not():
    from advisor.optimizer import optimize
    from advisor.simulate import planned_case

    case = case_from_dict(_fleet_request())
    plain = optimize(case, remedies=False)
    held = optimize(case, remedies=False, startup=True)
    sizes = {}
    for name, res in (("plain", plain), ("held", held)):
        planned = planned_case(case, res)
        gpus = [j.gpus for j in planned.jobs]
        sizes[name] = gpus
        end = 150.0
        jumps = [x for j in planned.jobs for x in job_jumps(j.gpus, 0.0, end, phase_s=j.phase_s)]
        exact = peak_mhz(jumps, end)
        if name == "plain":
            assert exact > LIMIT_MHZ  # the steady-state plan overshoots from rest
        else:
            assert exact <= LIMIT_MHZ  # the start-up plan holds (the closed form)
            assert simulate(planned).results["peak_mhz"].max() <= LIMIT_MHZ
    assert sum(sizes["held"]) < sum(sizes["plain"])
    assert any("--startup" in n for n in held.notes)


def test_the_startup_rows_bind_the_plan_at_the_bound():
    """The plan with --startup uses the start-up row to its limit: one more GPU of either job
    breaks it (the fleet's sum of per-GPU bounds, from advisor.optimizer.startup)."""
    from advisor.coefficients import Study
    from advisor.optimizer import optimize
    from advisor.optimizer.startup import startup_coefficients_hz

    case = case_from_dict(_fleet_request())
    res = optimize(case, remedies=False, startup=True)
    n = res.plan["n_gpu"].to_numpy(float)
    c = startup_coefficients_hz(Study.from_case(case), np.array([0, 1]), [PERIOD_S] * 2, [DUTY] * 2)
    used = float(c[0, 0] @ n) * 1e3
    assert used <= LIMIT_MHZ
    assert used + float(c[0, 0].min()) * 1e3 > LIMIT_MHZ * (1 - 1e-6)


def test_optimize_startup_command(tmp_path):
    import json

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(_fleet_request()))
    res = runner.invoke(app, ["optimize", str(path), "--startup", "-f", "json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["time_domain"]["exceeds"] is False
    plain = json.loads(runner.invoke(app, ["optimize", str(path), "-f", "json"]).stdout)
    assert plain["time_domain"]["startup_exceeds"] is True
    bad = runner.invoke(app, ["optimize", "ieee39-network", "--startup"])
    assert bad.exit_code == 2
    assert "--two-area" in bad.output


def test_a_fleet_whose_min_gpus_cannot_start_within_the_limit_is_diagnosed_on_its_start_up_row():
    """At 60 000 GPUs the zero-margin job's steady state holds (its N* is 91 886) but the
    start-up bound does not (it allows 40 664): infeasible, the binding row the start-up's."""
    from advisor.optimizer import optimize

    data = zero_margin_data()
    data["jobs"][0].update(gpus=100_000, min_gpus=60_000)
    res = optimize(case_from_dict(data), remedies=False, startup=True)
    assert res.status == "infeasible"
    rows = [b["mode"] for b in res.diagnosis["binding"] if "mode" in b]
    assert rows == ["inter-area start-up"]
    assert optimize(case_from_dict(data), remedies=False).status == "optimal"


def test_a_padding_job_planned_with_startup_starts_within_the_limit():
    """A padding job (its period free up to 3 s): the relaxation's cells bound the start-up rows
    below by the steady lines and the least mean, and the plan simulated from rest holds."""
    from advisor.optimizer import optimize
    from advisor.simulate import planned_case

    data = zero_margin_data()
    data["jobs"][0].update(
        gpus=100_000, min_gpus=10_000, schedule={"kind": "padding", "max_iteration_period_s": 3.0}
    )
    case = case_from_dict(data)
    res = optimize(case, startup=True)
    assert res.status in ("optimal", "feasible")
    planned = planned_case(case, res)
    assert simulate(planned).results["peak_mhz"].max() <= LIMIT_MHZ
    assert res.upper_bound is None or res.upper_bound >= res.objective


def test_beyond_twenty_jobs_the_stop_is_the_bound_alone(monkeypatch):
    """The per-job simulation of each stop costs one fleet run per job; past
    STOP_SIMULATED_JOBS only the bound is computed, the same bound."""
    import advisor.simulate as sim_mod

    case = case_from_dict(two_job_data())
    full = sim_mod.stop_check(case)
    monkeypatch.setattr(sim_mod, "STOP_SIMULATED_JOBS", 1)
    alone = sim_mod.stop_check(case)
    assert alone["peak_mhz"].isna().all()
    assert np.allclose(alone["bound_mhz"], full["bound_mhz"], rtol=1e-12)
    assert (alone["exceeds"] == full["exceeds"]).all()


def test_a_planning_margin_holds_the_start_up_to_the_planning_limit():
    """Issue 18, items 1 and 4 together: with a planning margin the start-up is checked, and its
    soft start computed, against the limit less the margin. The zero-margin job at 90 % of its
    size peaks from rest below the 40 mHz limit but above a 36 mHz planning limit (the closed
    form); its steady state is within both."""
    data = zero_margin_data()
    data["jobs"][0]["gpus"] = round(0.9 * data["jobs"][0]["gpus"])
    data["planning_margin_mhz"] = 4.0
    case = case_from_dict(data)
    n = case.jobs[0].gpus
    steady = ref.steady_peak_fourier_hz(PERIOD_S, DUTY, n, FK_HZ, ZETA) * 1e3
    start = peak_mhz(job_jumps(n, 0.0, 120.0), 120.0)
    assert steady <= 36.0 < start < LIMIT_MHZ
    check = time_domain_check(simulate(case))
    assert check.limit_mhz == pytest.approx(36.0, abs=1e-12)
    assert check.startup_exceeds
    s = check.soft_start_s
    end = 150.0 + s
    at = peak_mhz(job_jumps(n, 0.0, end, soft_s=s), end)
    shorter = peak_mhz(job_jumps(n, 0.0, end, soft_s=s - 0.1), end)
    assert at <= 36.0 < shorter
