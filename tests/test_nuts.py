"""The NUTS driver: pooled, gradient-informed warmup (rowbayes.infer._nuts)."""

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rowbayes.infer import _nuts as nuts
from rowbayes.infer._nuts import adaptation_windows, sample_nuts

SIGMA = np.array([0.01, 0.3, 1.0, 5.0, 100.0])  # coordinates' sds, 4 decades apart
MU = np.array([1.0, -2.0, 0.5, 10.0, -300.0])


def gaussian_potential(x):
    return 0.5 * jnp.sum(((x - MU) / SIGMA) ** 2)


def far_starts(chains):
    """Starts 3-10 sds from the mean, different per chain."""
    offsets = np.linspace(3.0, 10.0, chains)[:, None] * np.array([1, -1, 1, -1, 1])
    return MU + offsets * SIGMA


@pytest.mark.parametrize(
    "warmup, expected",
    [
        (300, [(0, 10), (10, 30), (30, 70), (70, 150), (150, 250)]),
        (1000, [(0, 10), (10, 30), (30, 70), (70, 150), (150, 310), (310, 630), (630, 950)]),
        (100, [(0, 10), (10, 30), (30, 80)]),
        (19, []),
    ],
)
def test_adaptation_windows_reference(warmup, expected):
    assert adaptation_windows(warmup) == expected


@pytest.mark.parametrize("warmup", [20, 57, 150, 301, 2000])
def test_adaptation_windows_are_contiguous_and_leave_a_final_buffer(warmup):
    w = adaptation_windows(warmup)
    assert w[0][0] == 0
    assert all(a[1] == b[0] for a, b in zip(w[:-1], w[1:], strict=True))
    assert w[-1][1] == warmup - min(50, warmup // 5)
    sizes = [b - a for a, b in w]
    assert all(s2 >= s1 for s1, s2 in zip(sizes[:-1], sizes[1:], strict=True))


@pytest.mark.parametrize("chains", [2, 8])  # 2: parallel on the 4 test devices; 8: vectorized
def test_pooled_mass_is_exact_for_a_gaussian(chains):
    """For a Gaussian, ∇U = (x − μ)/σ², so √(Var x / Var ∇U) = σ² for any draws, and the
    scaled draws and gradients have equal covariances, so the low-rank correction is the
    identity: the adapted inverse mass is diag(σ²) to rounding."""
    res = sample_nuts(
        gaussian_potential, far_starts(chains), jax.random.key(0), warmup=300, draws=50
    )
    np.testing.assert_allclose(res.inverse_mass, np.diag(SIGMA**2), rtol=1e-9, atol=1e-12)


# a Gaussian whose coordinates move together: eigenvalues 1 + 7ρ and 1 − ρ (7 times) of the
# correlation, 82 to 1 apart, which a diagonal mass cannot undo
RHO, SCALE = 0.9, np.array([0.1, 0.3, 1.0, 3.0, 10.0, 0.5, 2.0, 0.05])
COV = SCALE[:, None] * ((1 - RHO) * np.eye(8) + RHO) * SCALE[None, :]
PREC = np.linalg.inv(COV)


def correlated_potential(x):
    return 0.5 * x @ jnp.asarray(PREC) @ x


@pytest.mark.parametrize("chains", [2, 8])
def test_pooled_mass_of_a_correlated_gaussian_is_its_covariance(chains):
    """With 8 coordinates the low-rank correction (10 directions, from a 20-dimensional
    subspace of the draws' and gradients' principal directions) spans the whole space, and
    for a Gaussian its estimate is exact: the geometric mean of the scaled draws' covariance
    and the inverse of the scaled gradients' is the covariance, for any draws. So the adapted
    inverse mass is COV (a pooling bug, or a diagonal-only mass, would miss it)."""
    starts = np.linspace(-3.0, 3.0, chains)[:, None] * SCALE
    res = sample_nuts(correlated_potential, starts, jax.random.key(4), warmup=300, draws=50)
    np.testing.assert_allclose(res.inverse_mass, COV, rtol=1e-6, atol=1e-9)


def test_draws_of_a_gaussian_match_its_moments():
    """Means and variances within 4 Monte Carlo standard errors (ESS from ArviZ), from starts
    up to 10 sds away: the start move, warmup and sampling together are a valid sampler."""
    res = sample_nuts(gaussian_potential, far_starts(4), jax.random.key(1), warmup=300, draws=1000)
    assert res.z.shape == (4, 1000, 5)
    std = (res.z - MU) / SIGMA
    for j in range(5):
        x = std[:, :, j]
        se_mean = 1.0 / np.sqrt(float(az.ess(x)))
        assert abs(x.mean()) < 4 * se_mean
        x2 = x**2
        se_var = np.sqrt(2.0) / np.sqrt(float(az.ess(x2)))  # sd of a χ²₁ variate is √2
        assert abs(x2.mean() - 1.0) < 4 * se_var
    assert not res.stats["diverging"].any()


def test_sampling_phase_uses_fixed_adapted_kernel_parameters():
    res = sample_nuts(gaussian_potential, far_starts(4), jax.random.key(2), warmup=200, draws=300)
    step = res.stats["step_size"]
    assert step.shape == (4, 300)
    assert np.all(step == step[:, :1]) and np.all(step > 0)
    # dual averaging aims the mean acceptance at the target (0.8); it is not exact, so the
    # check is loose: a broken adaptation lands near 0 or 1
    assert 0.6 < res.stats["acceptance_rate"].mean() < 0.95
    assert res.stats["n_steps"].dtype == np.int32


@pytest.mark.parametrize("chains", [2, 8])  # 2 parallel on the 4 test devices, 8 vectorized
def test_progress_bar_counts_every_chain(capsys, monkeypatch, chains):
    """The chains' callbacks count every iteration of every chain (80 per chain here, a
    multiple of the update interval) before the bar is closed."""
    counted = []
    close = nuts._Progress.close
    monkeypatch.setattr(
        nuts._Progress, "close", lambda self: (counted.append(self.bar.n), close(self))
    )
    sample_nuts(
        gaussian_potential,
        far_starts(chains),
        jax.random.key(3),
        warmup=40,
        draws=40,
        progress=True,
    )
    total = chains * 80
    assert counted == [total]
    err = capsys.readouterr().err
    assert f"NUTS, {chains} chains" in err and f"{total}/{total}" in err


def test_a_seed_reproduces_its_draws_on_one_machine():
    """The same key gives the same draws (here, in one process); another key other draws."""

    def run(seed):
        key = jax.random.key(seed)
        return sample_nuts(gaussian_potential, far_starts(2), key, warmup=30, draws=20).z

    a, b, c = run(5), run(5), run(6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
