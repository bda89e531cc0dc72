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
