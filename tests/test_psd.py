"""Particle-size distributions: moments, volume fractions, reproducibility, bad input."""

import numpy as np
import pytest
from scipy import stats

from chemcompact_core.errors import InputError
from dem.psd import (Gaussian, Linear, Uniform, distribution_from_config, distribution_from_diameters,
                     grain_measure, make_distribution, sample_radii)


def test_gaussian_matches_truncated_normal_moments():
    g = Gaussian(80e-6, 160e-6)  # Eq. 29: mean 120 um, std 40 um, truncated at +-1 std
    r = sample_radii(g, 40000, rng=3)
    ref = stats.truncnorm(-1.0, 1.0, loc=g.mean, scale=g.std)
    n = r.size
    assert r.min() >= 80e-6 and r.max() <= 160e-6
    assert abs(r.mean() - ref.mean()) < 4 * ref.std() / np.sqrt(n)
    # std of the sample std ~ std / sqrt(2n) (close enough for a light-tailed law)
    assert abs(r.std() - ref.std()) < 4 * ref.std() / np.sqrt(2 * n)
    assert abs(ref.std() / g.std - 0.5396) < 1e-3  # truncation at +-1 std shrinks the std to 0.54 std


def test_linear_is_flat_in_radius_and_uniform_is_single_size():
    r = sample_radii(Linear(1.0, 3.0), 20000, rng=1)
    assert r.min() >= 1.0 and r.max() <= 3.0
    assert stats.kstest(r, stats.uniform(1.0, 2.0).cdf).pvalue > 1e-3
    assert np.all(sample_radii(Uniform(90e-6), 10, rng=1) == 90e-6)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("frac", [0.2, 0.5, 0.8])
def test_bimodal_volume_fractions_within_one_grain(dim, frac):
    b = distribution_from_diameters("bimodal", diameters=[100e-6, 180e-6], fractions=[frac, 1 - frac])
    assert b.r_small == 50e-6 and b.r_large == 90e-6  # labels are diameters
    vs, vl = grain_measure(b.r_small, dim), grain_measure(b.r_large, dim)
    target = 400 * vl
    r = sample_radii(b, target_solid=target, dim=dim, rng=5)
    v = grain_measure(r, dim)
    v_small = v[r == b.r_small].sum()
    assert abs(v_small - frac * target) <= 0.5 * vs + 1e-30
    assert abs(v.sum() - v_small - (1 - frac) * target) <= 0.5 * vl
    # by count: the fraction is the closest achievable
    r = sample_radii(b, 500, dim=dim, rng=5)
    v = grain_measure(r, dim)
    f = v[r == b.r_small].sum() / v.sum()
    assert r.size == 500 and abs(f - frac) <= vl / v.sum()


def test_target_volume_met_within_one_grain_and_reproducible():
    g = make_distribution("gaussian", r_lo=80e-6, r_hi=160e-6)
    target = 2e-6
    r1 = sample_radii(g, target_solid=target, dim=2, rng=11)
    r2 = sample_radii(g, target_solid=target, dim=2, rng=11)
    assert np.array_equal(r1, r2)
    assert abs(grain_measure(r1, 2).sum() - target) <= 0.5 * grain_measure(160e-6, 2)
    assert not np.array_equal(r1[:10], sample_radii(g, target_solid=target, dim=2, rng=12)[:10])
    # the first grains do not depend on the target (fixed-size chunks of the stream)
    r3 = sample_radii(g, target_solid=3 * target, dim=2, rng=11)
    assert np.array_equal(r3[: r1.size - 1], r1[:-1])


def test_user_list_and_config():
    d = distribution_from_diameters("list", diameters=[100e-6, 200e-6, 300e-6])
    assert np.allclose(sample_radii(d, rng=0), [50e-6, 100e-6, 150e-6])
    cfg = {"distribution": "gaussian", "d_lo": 160e-6, "d_hi": 320e-6}
    g = distribution_from_config(cfg)
    assert (g.r_lo, g.r_hi) == (80e-6, 160e-6)


@pytest.mark.parametrize("call, words", [
    (lambda: Uniform(-1e-4), "not positive"),
    (lambda: Linear(0.0, 1e-4), "not positive"),
    (lambda: Gaussian(2e-4, 1e-4), "r_lo"),
    (lambda: make_distribution("bimodal", radii=[1e-4, 2e-4], fractions=[0.3, 0.6]), "sum to 1"),
    (lambda: make_distribution("lognormal", r=1.0), "unknown distribution"),
    (lambda: make_distribution("linear", r_lo=1.0), "needs parameter"),
    (lambda: sample_radii(Uniform(1.0), 0, rng=1), "n >= 1"),
    (lambda: sample_radii(Uniform(1.0), 5, rng=-2), "seed"),
    (lambda: sample_radii(Uniform(1.0), target_solid=-1.0, rng=1), "target_solid"),
])
def test_bad_input_one_line_error(call, words):
    with pytest.raises(InputError) as e:
        call()
    assert words in str(e.value) and "\n" not in str(e.value) and ":" in str(e.value)
