import pytest

from bench.stats import mean_std, wilson_interval


@pytest.mark.parametrize(
    ("successes", "n", "low", "high"),
    [(0, 10, 0.0, 0.2775), (10, 10, 0.7225, 1.0), (50, 100, 0.4038, 0.5962), (195, 200, 0.9428, 0.9893)],
)
def test_wilson_interval_known_values(successes, n, low, high):
    lo, hi = wilson_interval(successes, n)
    assert lo == pytest.approx(low, abs=1e-4) and hi == pytest.approx(high, abs=1e-4)


@pytest.mark.parametrize("n", [1, 6, 7, 200])
def test_wilson_interval_reaches_exactly_0_and_1_at_the_ends(n):
    assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_wilson_interval_contains_the_rate_and_narrows_with_n():
    lo10, hi10 = wilson_interval(7, 10)
    lo1000, hi1000 = wilson_interval(700, 1000)
    assert lo10 < lo1000 < 0.7 < hi1000 < hi10


@pytest.mark.parametrize(("successes", "n"), [(-1, 10), (11, 10), (0, 0)])
def test_wilson_interval_refuses_impossible_counts(successes, n):
    with pytest.raises(ValueError):
        wilson_interval(successes, n)


def test_mean_std_is_the_sample_deviation():
    assert mean_std([0.5, 0.7, 0.9]) == pytest.approx((0.7, 0.2))
    assert mean_std([0.8]) == (0.8, None)
