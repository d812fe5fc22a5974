"""The int8 scheme (export/quantize.py) against TFLite's integer definitions written out with
Python's exact integers, and the quantised network against the float one."""
import numpy as np
import pytest

from export.errors import ExportError
from export.network import InputStage, Layer, Network
from export import quantize as qz
from export.int8_cost import random_network

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def srdhm_exact(a: int, b: int) -> int:
    """gemmlowp's SaturatingRoundingDoublingHighMul with Python integers."""
    if a == b == INT32_MIN:
        return INT32_MAX
    ab = a * b
    nudge = (1 << 30) if ab >= 0 else 1 - (1 << 30)
    v = ab + nudge
    q = abs(v) // (1 << 31)  # C's division truncates toward zero
    return q if v >= 0 else -q


def rdbp_exact(x: int, e: int) -> int:
    """gemmlowp's RoundingDivideByPOT with Python integers (>> is arithmetic)."""
    mask = (1 << e) - 1
    rem = x & mask
    thr = (mask >> 1) + (1 if x < 0 else 0)
    return (x >> e) + (1 if rem > thr else 0)


def test_integer_primitives_equal_the_exact_definitions():
    rng = np.random.default_rng(0)
    a = np.concatenate([rng.integers(INT32_MIN, INT32_MAX, 4000, endpoint=True),
                        [INT32_MIN, INT32_MAX, 0, -1, 1, INT32_MIN]]).astype(np.int64)
    b = np.concatenate([rng.integers(INT32_MIN, INT32_MAX, 4000, endpoint=True),
                        [INT32_MIN, INT32_MAX, 0, -1, 1, INT32_MAX]]).astype(np.int64)
    got = qz.saturating_rounding_doubling_high_mul(a, b)
    assert [int(v) for v in got] == [srdhm_exact(int(x), int(y)) for x, y in zip(a, b)]
    e = rng.integers(0, 32, a.size)
    got = qz.rounding_divide_by_pot(a, e)
    assert [int(v) for v in got] == [rdbp_exact(int(x), int(k)) for x, k in zip(a, e)]


def test_multiplier_represents_the_real_scale():
    real = np.exp(np.random.default_rng(1).uniform(np.log(1e-7), np.log(50.0), 2000))
    m0, shift = qz.quantize_multiplier(real)
    assert ((m0 >= 2**30) & (m0 < 2**31)).all()
    np.testing.assert_allclose(m0 * 2.0 ** (shift - 31), real, rtol=2.0**-30)
    with pytest.raises(ExportError, match="not a positive number"):
        qz.quantize_multiplier(np.array([np.nan]))


def test_requantisation_rounds_the_real_product():
    rng = np.random.default_rng(2)
    acc = rng.integers(-2**20, 2**20, 5000)
    real = np.exp(rng.uniform(np.log(1e-5), np.log(0.5), 5000))
    m0, shift = qz.quantize_multiplier(real)
    got = qz.multiply_by_quantized_multiplier(acc, m0, shift)
    # two roundings (the Q31 product, then the shift): within 3/4 of a step of the real
    # product, and within half a step (correctly rounded) on nearly all
    err = np.abs(got - acc * real)
    assert err.max() <= 0.75 + 1e-6 and np.mean(err <= 0.5 + 1e-6) > 0.95


def test_zero_is_exact_and_ranges_hold_zero():
    for low, high in [(-1.0, 2.0), (0.3, 5.0), (-4.0, -0.5), (-1e-3, 7.0)]:
        t = qz.tensor_quant(low, high)
        assert t.dequantize(t.quantize(0.0)) == 0.0
        assert -128 <= t.zero_point <= 127
        assert t.dequantize(t.quantize(np.array([min(low, 0), max(high, 0)]))) == \
            pytest.approx([min(low, 0), max(high, 0)], abs=t.scale / 2 + 1e-12)
    with pytest.raises(ExportError, match="non-finite"):
        qz.tensor_quant(-np.inf, 1.0)


@pytest.mark.parametrize("sizes,activation", [([7, 14, 1], "elu"), ([48, 128, 128, 12], "elu"),
                                              ([10, 32, 32, 4], "tanh"), ([10, 32, 4], "relu")])
def test_int8_network_tracks_the_float_one(sizes, activation):
    net = random_network(sizes, activation)
    rng = np.random.default_rng(4)
    mean = net.input_stage.mean
    calib = mean + rng.normal(size=(2000, sizes[0])) / net.input_stage.inv_std
    held_out = mean + rng.normal(size=(500, sizes[0])) / net.input_stage.inv_std
    qnet = qz.quantize(net, qz.calibrate(net, calib))
    want = net.to_torch()(__import__("torch").as_tensor(held_out, dtype=__import__("torch").float32))
    want = want.detach().numpy()
    got = qnet.forward(held_out)
    spread = want.max(axis=0) - want.min(axis=0)
    # int8 activations: a few percent of the output's range, never a wrong sign of magnitude
    assert (np.abs(got - want).max(axis=0) < 0.06 * spread).all(), np.abs(got - want).max(axis=0) / spread
    for layer, err in zip([l for l in qnet.layers if l.lut is not None], qnet.lut_errors()):
        assert err <= layer.out.scale / 2 + 1e-9


def test_forward_int_is_integer_and_bounded():
    net = random_network([7, 14, 1])
    rng = np.random.default_rng(5)
    qnet = qz.quantize(net, qz.calibrate(net, rng.normal(size=(500, 7))))
    q = rng.integers(-128, 128, size=(300, 7))
    acc = qnet.forward_int(q)
    assert acc.dtype == np.int64 and (np.abs(acc) < 2**31).all()
    hidden = qnet.layers[0]
    pre = np.clip(qz.multiply_by_quantized_multiplier(qz.accumulate(hidden, q), hidden.multiplier,
                                                      hidden.shift) + hidden.pre.zero_point, -128, 127)
    assert (hidden.lut[pre + 128] >= -128).all() and (hidden.lut[pre + 128] <= 127).all()


def test_bad_calibration_is_one_clear_error():
    net = random_network([7, 14, 1])
    with pytest.raises(ExportError, match="NaN or Inf"):
        qz.calibrate(net, np.full((10, 7), np.nan))
    with pytest.raises(ExportError, match=r"shape \(n, 7\)"):
        qz.calibrate(net, np.zeros((10, 6)))
    tanh_head = Network((Layer(np.ones((1, 7), np.float32), np.zeros(1, np.float32), "tanh"),))
    with pytest.raises(ExportError, match="last layer with activation 'tanh'"):
        qz.quantize(tanh_head, qz.calibrate(tanh_head, np.zeros((3, 7))))


def test_input_map_rounds_the_normalised_input_to_the_int8_grid():
    """The fixed-point input map (normalisation and quantisation in one) against exact real
    arithmetic: equal except within 2^-12 + 2^-14 |x A| of a half-way value, never a step off."""
    net = random_network([7, 14, 1])
    rng = np.random.default_rng(8)
    st = net.input_stage
    x = (st.mean + 2 * rng.normal(size=(20000, 7)) / st.inv_std).astype(np.float32)
    q = qz.quantize(net, qz.calibrate(net, x[:2000]))
    got = q.input_map.quantize(x)
    v = np.clip((x.astype(np.float64) - st.mean) * st.inv_std, -st.clip, st.clip) / q.input.scale \
        + q.input.zero_point
    exact = np.clip(np.floor(v + 0.5), -128, 127)
    # the product x * A is what carries the relative error (before the offset C is added)
    product = np.abs(x.astype(np.float64)) * st.inv_std / q.input.scale
    near_half = np.abs(v - np.floor(v) - 0.5) < 2.0**-12 + product * 2.0**-14
    assert (got[~near_half] == exact[~near_half]).all()
    assert (np.abs(got - exact) <= 1).all()
    assert np.mean(near_half) < 0.05
    special = np.array([[0.0, -0.0, 1e-45, -1e-45, 3e38, -3e38, 1.0]], np.float32)
    zp = q.input.zero_point
    out = q.input_map.quantize(special)[0]
    assert list(out[:4]) == list(q.input_map.quantize(np.zeros((1, 7), np.float32))[0][:4])
    assert out[4] == 127 and out[5] == -128 and -128 <= zp <= 127


def test_tie_margin_says_how_far_an_input_is_from_flipping_its_rounding():
    net = random_network([3, 6, 1], input_stage=False)
    q = qz.quantize(net, qz.calibrate(net, np.random.default_rng(9).normal(size=(200, 3))))
    s, zp = q.input.scale, q.input.zero_point
    on_grid = np.array([[s * 3, s * -2, 0.0]], np.float32)   # on int8 values: half a step from ties
    near_tie = np.array([[s * 3.5, s * -2, 0.0]], np.float32)  # one input at a tie
    assert q.input_map.tie_margin(on_grid)[0] > 0.49
    assert q.input_map.tie_margin(near_tie)[0] < 0.01
    clamped = np.array([[1e6, -1e6, 0.0]], np.float32)
    assert q.input_map.tie_margin(clamped)[0] > 0.49 and -128 <= zp <= 127
