"""Tests for what the mutation run (``benchmarks/mutation.py``) found untested in ``forcing``.

Each one kills a mutant that survived the run's test subset (listed in
``benchmarks/results/mutation.json``); the references are stated per test.
"""

from __future__ import annotations

import numpy as np
import pytest

from advisor.forcing import GPU_CATALOGUE, harmonic_frequency_hz, swing_per_gpu_w


def test_harmonic_frequency_is_n_over_the_period():
    """Harmonic n of a square wave of period T sits at n f_c = n / T (paper Sec. III-D, "harmonic
    n ... at frequency n f_c"): at T = 2.5 s the lines 1..4 are at 0.4, 0.8, 1.2, 1.6 Hz."""
    got = harmonic_frequency_hz(np.arange(1, 5), 2.5)
    assert got == pytest.approx([0.4, 0.8, 1.2, 1.6], rel=1e-12)


def test_idle_equal_to_tdp_is_no_swing_not_an_error():
    """idle_w may equal tdp_w (the check is "must not exceed"): the swing (P_TDP - P_idle) / eta of
    the paper's eq. for Delta P is then exactly zero."""
    assert float(swing_per_gpu_w(400.0, 400.0, 0.9)) == 0.0
    with pytest.raises(ValueError, match="must not exceed"):
        swing_per_gpu_w(400.0, 400.5, 0.9)


@pytest.mark.parametrize(
    ("name", "tdp_w"),
    [
        # NVIDIA data sheets: H100 SXM5 700 W, H200 SXM 700 W, A100 SXM4 400 W, B200 1000 W
        ("H100", 700.0),
        ("H200", 700.0),
        ("A100", 400.0),
        ("B200", 1000.0),
    ],
)
def test_catalogue_tdp_is_the_data_sheet_figure(name, tdp_w):
    """The built-in models' TDP is the vendor's data-sheet maximum power."""
    assert GPU_CATALOGUE[name].tdp_w == tdp_w


def test_h200_idle_is_the_h100_idle_of_the_paper():
    """The H200's idle is taken as the H100's, which is the paper's Table I figure (about 100 W)."""
    assert GPU_CATALOGUE["H200"].idle_w == GPU_CATALOGUE["H100"].idle_w == 100.0


def test_efficiency_is_in_the_half_open_interval():
    """eta_PS is in (0, 1] (the check's message): a lossless chain, eta = 1, is allowed and the
    grid-side swing is then the board swing P_TDP - P_idle; eta = 0 is refused (no division by
    zero into an infinite swing)."""
    assert float(swing_per_gpu_w(700.0, 100.0, 1.0)) == pytest.approx(600.0, rel=1e-12)
    with pytest.raises(ValueError, match=r"efficiency must be in \(0, 1\]"):
        swing_per_gpu_w(700.0, 100.0, 0.0)
    with pytest.raises(ValueError, match=r"efficiency must be in \(0, 1\]"):
        swing_per_gpu_w(700.0, 100.0, 1.01)
