import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jarc
import jarc.signals as net


def _run(network, send, key):
    ts = jnp.arange(send.shape[0]) * network.sample_period
    keys = jax.random.split(key, send.shape[0])

    def body(state, x):
        s, t, k = x
        delivered, state = network.transmit(state, s, t, k)
        return state, (delivered, network.own_rate(state))

    _, (delivered, rate) = jax.lax.scan(body, network.init(), (send, ts, keys))
    return np.asarray(delivered), np.asarray(rate)


def test_sliding_rate_counts_the_last_second_exactly():
    network = net.IdealNetwork()
    send = jnp.asarray(np.arange(3000) % 4 == 0)  # 250 packets/s
    delivered, rate = _run(network, send, jax.random.key(0))
    assert np.array_equal(delivered, np.asarray(send))
    # after the 1 s window fills, the rate is exactly 250/s
    assert np.allclose(rate[1000:], 250.0)
    # brute force over the window
    brute = np.array([np.asarray(send)[max(0, k - 999) : k + 1].sum() for k in range(3000)]) / 1.0
    assert np.allclose(rate, brute)


def test_rate_cap_stochastic_thins_a_1khz_stream_to_the_cap():
    network = net.RateCap(max_rate=250.0)
    send = jnp.ones(6000, dtype=bool)
    delivered, _ = _run(network, send, jax.random.key(1))
    frac = delivered[1000:].mean()
    assert abs(frac - 0.25) < 0.02
    # a stream below the cap is untouched
    slow = jnp.asarray(np.arange(6000) % 5 == 0)  # 200/s
    delivered, _ = _run(network, slow, jax.random.key(2))
    assert np.array_equal(delivered, np.asarray(slow))


def test_rate_cap_window_mode_never_exceeds_the_budget():
    network = net.RateCap(max_rate=250.0, mode="window", cap_window=0.1)
    delivered, _ = _run(network, jnp.ones(3000, dtype=bool), jax.random.key(0))
    windows = np.convolve(delivered.astype(int), np.ones(100, dtype=int))[: delivered.size]
    assert windows.max() <= 25
    assert abs(delivered.mean() - 0.25) < 0.01


def test_congestion_dropout_matches_the_documented_formula():
    network = net.CongestionDropout()
    state = network.init()
    # idle, own rate 0: no loss; congested: q = (0.8 + r/2000 - 0.75)/0.25
    assert float(network.loss_probability(state, 1.0)) == 0.0
    assert np.isclose(float(network.loss_probability(state, 20.0)), 0.2)
    send = jnp.asarray(np.arange(30000) % 10 == 0)  # 100 packets/s
    delivered, rate = _run(network, send, jax.random.key(3))
    idle = delivered[1000:15000][np.asarray(send)[1000:15000]]
    congested = delivered[16000:][np.asarray(send)[16000:]]
    assert idle.all()
    expected_loss = 0.2 + 100.0 / 500.0
    assert abs((1 - congested.mean()) - expected_loss) < 0.05


def test_network_state_is_a_module_with_exact_windows():
    """`init()` gives a `NetworkState` (an `eqx.Module`); the send window holds
    `rate_window / sample_period` flags; only `RateCap` keeps a delivery window."""
    for network in (net.IdealNetwork(), net.CongestionDropout(), net.RateCap()):
        state = network.init()
        assert isinstance(state, jarc.extend.NetworkState) and isinstance(state, eqx.Module)
        assert state.sent.ring.shape == (1000,) and int(state.sent.count) == 0
    assert net.IdealNetwork().init().delivered is None
    assert net.RateCap(cap_window=0.1).init().delivered.ring.shape == (100,)
    # a 3-sample window: the count is the number of True flags among the last three pushes
    window = net.WindowCount.empty(3)
    counts = []
    for flag in (True, True, False, True, False, False, True):
        window = window.push(jnp.asarray(flag))
        counts.append(int(window.count))
    assert counts == [1, 2, 2, 2, 1, 1, 1]


def test_same_key_same_bits_and_bad_input():
    network = net.RateCap()
    send = jnp.ones(2000, dtype=bool)
    a, _ = _run(network, send, jax.random.key(5))
    b, _ = _run(network, send, jax.random.key(5))
    c, _ = _run(network, send, jax.random.key(6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    with pytest.raises(ValueError, match=r"max_rate.*-1.*updates/s"):
        net.RateCap(max_rate=-1.0)
    with pytest.raises(ValueError, match=r"occupation.*120.*%"):
        net.OccupationSchedule(levels=(20.0, 120.0))
