import pytest

from common.beta import ConstantBeta, ExponentialBeta, LinearBeta, beta_schedule


def test_exponential_is_base_to_the_i_minus_1():
    schedule = ExponentialBeta(0.9)
    assert schedule(1) == 1.0
    assert schedule(2) == pytest.approx(0.9)
    assert schedule(18) == pytest.approx(0.9**17)


def test_zero_base_lets_the_learner_act_from_iteration_2():
    schedule = beta_schedule("exponential", 0.0, 5)
    assert [schedule(i) for i in range(1, 4)] == [1.0, 0.0, 0.0]


def test_constant_and_linear():
    assert ConstantBeta(1.0)(7) == 1.0
    linear = LinearBeta(1.0, 0.2, 5)
    assert [round(linear(i), 6) for i in range(1, 7)] == [1.0, 0.8, 0.6, 0.4, 0.2, 0.2]


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_base_outside_unit_interval_is_refused(bad):
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ExponentialBeta(bad)


@pytest.mark.parametrize("bad", [0, -3, 1.5, True])
def test_iteration_must_be_a_positive_integer(bad):
    with pytest.raises(ValueError, match="iteration"):
        ExponentialBeta(0.5)(bad)


def test_unknown_schedule_is_refused():
    with pytest.raises(ValueError, match="unknown beta schedule"):
        beta_schedule("cosine", 0.5, 3)
