"""ControllerClock: the controller's times on the ROS clock, against a simulated link with known latency."""

import numpy as np

from cyl_locator.robot.controller_clock import ControllerClock

EPOCH_NS = 1_798_000_000_000_000_000  # the ROS clock (system time) in ns


def test_stamps_are_the_sampling_times_up_to_the_least_latency():
    rng = np.random.default_rng(3)
    clock = ControllerClock()
    errors = []
    for k in range(500):  # 50 Hz for 10 s; latency 2 to 9 ms, 2 ms every 0.1 s
        sampled_s = 123.456 + 0.02 * k  # the controller's time of the state read
        latency_ns = 2_000_000 if k % 5 == 0 else int(rng.uniform(2e6, 9e6))
        arrived = EPOCH_NS + round(sampled_s * 1e9) + latency_ns
        stamp = clock.stamp_ns(sampled_s, arrived)
        errors.append(stamp - (EPOCH_NS + round(sampled_s * 1e9)))  # against the true sampling time
    assert errors == [2_000_000] * 500  # from the first least-latency read on: the offset + 2 ms exactly
    assert all(0 < e <= 9_000_000 for e in errors)


def test_a_starved_reader_stamps_old_states_when_they_were_sampled():
    """Reader and link starved for 1.5 s; when they resume, the states queued meanwhile are read, 1.5 s old at first
    (by the least offset of the last 0.2 s alone, the first was stamped 1.5 s late)."""
    clock = ControllerClock()
    errors, queued = [], 0
    for k in range(600):  # 50 Hz, 2 ms latency; no read from 3 s to 4.5 s, then 25 queued states a read
        if 150 <= k < 225:
            continue
        queued = min(queued + 25, k) if k >= 225 else k
        sampled_s = 0.02 * queued
        arrived = EPOCH_NS + k * 20_000_000 + 2_000_000
        errors.append(clock.stamp_ns(sampled_s, arrived) - (EPOCH_NS + round(sampled_s * 1e9)))
    assert errors == [2_000_000] * 525


def test_a_clock_falling_behind_is_followed_and_a_restart_starts_afresh():
    clock = ControllerClock(window_s=0.2)
    lags = []
    for k in range(1000):  # a simulator's clock running at 90 % of real time
        arrived = EPOCH_NS + k * 20_000_000
        lags.append(arrived - clock.stamp_ns(0.9 * 0.02 * k, arrived))
    assert max(lags) <= 20_000_000  # at most a window's worth (0.2 s) of the 10 % shortfall
    arrived = EPOCH_NS + 1000 * 20_000_000
    assert clock.stamp_ns(0.5, arrived) == arrived  # restarted: 0.5 s of controller time, read now


def test_the_last_state_read_again_gets_no_stamp_and_its_silence_grows():
    """A dead link keeps giving its last state: read again, it is not stamped anew."""
    clock = ControllerClock()
    first = EPOCH_NS + 5_000_000
    assert clock.silent_ns(first) == 0  # nothing read yet
    assert clock.stamp_ns(1.0, first) == first
    for k in range(1, 101):  # the same state every 20 ms for 2 s
        assert clock.stamp_ns(1.0, first + k * 20_000_000) is None
    assert clock.silent_ns(first + 100 * 20_000_000) == 2_000_000_000
    assert clock.stamp_ns(1.02, first + 2_020_000_000) is not None  # the link is back
    assert clock.silent_ns(first + 2_020_000_000) == 0
