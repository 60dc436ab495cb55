import math

import numpy as np
import pytest
from scipy.integrate import quad

from world.travel import Spread, cdf, pdf, quantile, standard_cdf, standard_quantile


@pytest.mark.parametrize("spread", list(Spread))
@pytest.mark.parametrize("mu", [1.0, 7.5, 42.0])
def test_cdf_is_the_integral_of_the_pdf(spread, mu):
    a = mu * spread.half_width_factor()
    for x in np.linspace(mu - 1.2 * a, mu + 1.2 * a, 23):
        integral, _ = quad(lambda s: float(pdf(s, mu, spread)), mu - a, max(x, mu - a))
        assert float(cdf(x, mu, spread)) == pytest.approx(integral if x > mu - a else 0.0, abs=1e-9)


@pytest.mark.parametrize("spread", list(Spread))
def test_quantile_inverts_cdf(spread):
    mu = 12.0
    a = mu * spread.half_width_factor()
    x = np.linspace(mu - a, mu + a, 101)
    np.testing.assert_allclose(quantile(cdf(x, mu, spread), mu, spread), x, atol=1e-9)
    u = np.linspace(0, 1, 101)
    np.testing.assert_allclose(standard_cdf(standard_quantile(u)), u, atol=1e-12)


def test_std_convention_has_standard_deviation_mu_over_three():
    rng = np.random.default_rng(3)
    mu = 20.0
    s = quantile(rng.random(400_000), mu, Spread.STD)
    assert s.mean() == pytest.approx(mu, rel=2e-3)
    assert s.std() == pytest.approx(mu / 3, rel=5e-3)
    assert s.min() >= mu * (1 - math.sqrt(5) / 3) - 1e-9


def test_half_width_convention_has_support_mu_plus_minus_mu_over_three():
    rng = np.random.default_rng(4)
    mu = 9.0
    s = quantile(rng.random(200_000), mu, Spread.HALF_WIDTH)
    assert s.min() >= mu - mu / 3 - 1e-9 and s.max() <= mu + mu / 3 + 1e-9
    assert s.std() == pytest.approx(mu / 3 / math.sqrt(5), rel=5e-3)


def test_unreachable_and_degenerate_means():
    assert float(cdf(1e6, math.inf)) == 0.0
    assert float(cdf(0.5, 0.0)) == 1.0
    assert float(cdf(-0.5, 0.0)) == 0.0
