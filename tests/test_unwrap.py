"""Unlimited yaw (thesis Algorithm 4.2): wrapped trajectories over many turns unwrap back."""
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from wrenchtab.errors import InputError, PoseError
from wrenchtab.runtime.yaw_unwrap import YawUnwrapper, unwrap_yaw


TWO_PI = 2 * math.pi


def _wrap(y):
    """Into (-pi, pi], as a motion-capture system reports yaw; samples already there unchanged."""
    y = np.asarray(y, dtype=float)
    w = y - TWO_PI * np.round(y / TWO_PI)
    w = np.where(w <= -math.pi, w + TWO_PI, np.where(w > math.pi, w - TWO_PI, w))
    return np.where((y > -math.pi) & (y <= math.pi), y, w)


def _stateful(samples, **kw):
    u = YawUnwrapper(**kw)
    return np.array([u(v) for v in samples])


def _check_unwraps_to(truth, tol=1e-9):
    wrapped = _wrap(truth)
    assert np.all(wrapped > -math.pi) and np.all(wrapped <= math.pi)
    for got in (unwrap_yaw(wrapped), _stateful(wrapped)):
        d = got - truth
        k = round(d[0] / TWO_PI)
        np.testing.assert_allclose(d, k * TWO_PI, rtol=0, atol=tol)
        if -math.pi < truth[0] <= math.pi:
            assert k == 0
            np.testing.assert_allclose(got, truth, rtol=0, atol=tol)
    return wrapped


@settings(max_examples=60, deadline=None)
@given(st.floats(-60.0, 60.0), st.floats(-20.0, 20.0), st.floats(0.0, 3.0), st.floats(0.0, 5.0),
       st.floats(0.0, TWO_PI), st.integers(400, 3000))
def test_smooth_trajectories_over_many_turns(y0, turns, amp, freq, phase, m):
    t = np.linspace(0.0, 1.0, m)
    truth = y0 + TWO_PI * turns * t + amp * np.sin(TWO_PI * freq * t + phase)
    assert np.abs(np.diff(truth)).max() < 0.5  # smooth: far below half a turn per sample
    wrapped = _check_unwraps_to(truth)
    np.testing.assert_allclose(unwrap_yaw(wrapped), np.unwrap(wrapped), rtol=0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(-math.pi, math.pi, exclude_min=True),
       st.lists(st.floats(-0.999 * math.pi, 0.999 * math.pi), min_size=1, max_size=300))
def test_steps_below_half_a_turn_are_followed(y0, steps):
    truth = y0 + np.concatenate([[0.0], np.cumsum(steps)])
    wrapped = _check_unwraps_to(truth)
    np.testing.assert_allclose(unwrap_yaw(wrapped), np.unwrap(wrapped), rtol=0, atol=1e-9)


def test_algorithm_4_2_example_in_degrees():
    u = YawUnwrapper(period=360.0)
    assert [u(v) for v in (179.0, -179.0, -90.0, 0.0, 90.0, 180.0, -179.0)] == \
        [179.0, 181.0, 270.0, 360.0, 450.0, 540.0, 541.0]
    np.testing.assert_array_equal(unwrap_yaw([179.0, -179.0, -90.0, 0.0], period=360.0),
                                  [179.0, 181.0, 270.0, 360.0])


def test_first_call_reset_and_continuing_from_a_yaw():
    u = YawUnwrapper()
    assert u.yaw is None
    assert u(3.0) == 3.0          # first measurement as it is
    assert u(-3.0) == pytest.approx(TWO_PI - 3.0)
    u.reset()
    assert u(-3.0) == -3.0
    u.reset(4 * math.pi)          # e.g. after two turns: continue there
    assert u(0.1) == pytest.approx(4 * math.pi + 0.1)
    assert YawUnwrapper(yaw=-TWO_PI)(3.0) == pytest.approx(3.0 - TWO_PI)


def test_vectorised_along_an_axis_and_trivial_sizes():
    rng = np.random.default_rng(3)
    truth = np.cumsum(rng.uniform(-2.5, 2.5, (3, 50)), axis=1)
    wrapped = _wrap(truth)
    got = unwrap_yaw(wrapped.T, axis=0).T
    np.testing.assert_allclose(got, unwrap_yaw(wrapped), rtol=0, atol=0)
    for row in range(3):
        np.testing.assert_allclose(got[row], _stateful(wrapped[row]), rtol=0, atol=1e-12)
    assert unwrap_yaw([]).shape == (0,)
    assert unwrap_yaw([1.0]).tolist() == [1.0]
    assert unwrap_yaw(2.0) == 2.0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_measurements_raise(bad):
    u = YawUnwrapper()
    u(0.5)
    with pytest.raises(PoseError, match=r"measured yaw = (nan|inf|-inf) rad is not finite; expected"):
        u(bad)
    assert u.yaw == 0.5  # the state is kept
    with pytest.raises(PoseError, match=r"yaw contains (nan|inf|-inf) \(sample 2"):
        unwrap_yaw([0.0, 1.0, bad])
    with pytest.raises(PoseError, match="yaw = .* expected a finite angle"):
        YawUnwrapper(yaw=bad)
    with pytest.raises(ValueError):  # PoseError is a ValueError
        u(bad)


def test_bad_inputs_raise():
    with pytest.raises(PoseError, match=r"measured yaw = 'x'; expected a finite angle in rad"):
        YawUnwrapper()("x")
    with pytest.raises(PoseError, match=r"measured yaw = \[1.0, 2.0\]; expected a finite angle"):
        YawUnwrapper()([1.0, 2.0])
    with pytest.raises(InputError, match=r"period = 0.0; expected a finite angle > 0"):
        YawUnwrapper(period=0.0)
    with pytest.raises(InputError, match=r"period = -1; expected a finite angle > 0"):
        unwrap_yaw([0.0, 1.0], period=-1)
    with pytest.raises(PoseError, match=r"yaw is not numeric \(list\)"):
        unwrap_yaw([0.0, "a"])
