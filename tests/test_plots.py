"""Figures: written as PNG or SVG, with the data the library computed on them."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from advisor import plots
from advisor.cli import app

runner = CliRunner()


@pytest.mark.parametrize("kind", ["map", "floor", "response"])
@pytest.mark.parametrize("suffix", [".png", ".svg"])
def test_cli_writes_each_figure(tmp_path, kind, suffix):
    out = tmp_path / f"fig{suffix}"
    res = runner.invoke(app, ["plot", kind, "ieee39", "--out", str(out)])
    assert res.exit_code == 0, res.output
    data = out.read_bytes()
    if suffix == ".png":
        assert data.startswith(b"\x89PNG")
    else:
        assert b"<svg" in data[:2000]


def test_bad_figure_name_is_a_clear_error(tmp_path):
    res = runner.invoke(app, ["plot", "map", "ieee39", "--out", str(tmp_path / "fig.pdf")])
    assert res.exit_code == 2
    assert "png or .svg" in res.stderr


def test_map_draws_the_criterion():
    # the line-rule curve of the ζ = 0.03 mode reaches the paper's floor 66 900 at resonance
    fig = plots.resonance_map("ieee39")
    ax = fig.axes[0]
    line = ax.get_lines()[0]
    x, y = line.get_data()
    assert round(float(np.min(y)), -2) == 66_900
    assert float(x[np.argmin(y)]) == pytest.approx(1 / 0.6, rel=2e-3)


def test_response_plots_request_and_plan():
    fig = plots.response("fleet", duration_s=60)
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert "request" in labels
    assert "plan" in labels


def test_map_log_axes_are_labelled_at_readable_ticks():
    # issue 13, item 4: every panel labels its period axis at 1, 2, 5, 10 s (the fleet scans
    # 1-10 s) and its N* axis at 1-2-5 steps in k/M, not only at the decades
    from advisor import screen

    lo, hi = screen("fleet").scan_periods_s
    assert (lo, hi) == (1.0, 10.0)
    fig = plots.resonance_map("fleet")
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.get_xscale() == "log"]
    assert len(panels) == 5
    for ax in panels:
        shown = [t.get_text() for t in ax.get_xticklabels() if t.get_visible() and t.get_text()]
        assert shown == ["1", "2", "5", "10"]
        ys = [t.get_text() for t in ax.get_yticklabels() if t.get_text()]
        assert len(ys) >= 3
        assert all(y[-1] in "kM" or y.isdigit() for y in ys), ys
        values = [float(y[:-1]) * (1e3 if y[-1] == "k" else 1e6) for y in ys if y[-1] in "kM"]
        assert all(round(v / 10 ** np.floor(np.log10(v)), 6) in (1, 2, 5) for v in values)
    for ax in panels:
        legend = ax.get_legend()
        assert min(t.get_fontsize() for t in legend.get_texts()) >= 8


def test_a_validation_of_one_period_shows_both_screens_as_points():
    # a new-user trial: `advisor validate --periods 2.5` drew the simulation's dot only, the
    # network and two-area "curves" being single points drawn as lines of no length
    from types import SimpleNamespace

    import pandas as pd

    from advisor import plots

    summary = pd.DataFrame(
        {"job": ["j"], "bus": [12], "output": ["bus 12"], "iteration_period_s": [2.5],
         "simulated_mhz": [10.0]}
    )  # fmt: skip
    curves = pd.DataFrame(
        {"job": ["j", "j"], "output": ["bus 12", "area a"], "iteration_period_s": [2.5, 2.5],
         "network_mhz": [9.9, 5.0], "two_area_mhz": [12.0, 6.0]}
    )  # fmt: skip
    result = SimpleNamespace(
        summary=summary, curves=curves, outputs={"bus 12": None, "area a": "a"}
    )
    fig = plots.validation_figure(result)
    ax = fig.axes[0]
    drawn = {line.get_label(): line for line in ax.get_lines()}
    assert drawn["network"].get_marker() not in (None, "None", "")
    assert drawn["two-area"].get_marker() not in (None, "None", "")
    plots.plt.close(fig)
