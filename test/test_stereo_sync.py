"""Stereo pairing by stamp: exact, approximate, unpaired and stale frames counted."""

from cyl_locator.capture.stereo_sync import Frame, StereoPairer

MS = 1_000_000


def frame(stamp_ms: float, received_ms: float | None = None) -> Frame:
    return Frame(round(stamp_ms * MS), round((received_ms if received_ms is not None else stamp_ms) * MS),
                 stamp_ms)


def test_exact_pairs_need_identical_stamps():
    p = StereoPairer()
    assert p.add("left", frame(100)) is None
    assert p.add("right", frame(100.5)) is None  # 0.5 ms apart: no exact pair
    assert p.nearest_waiting_mismatch_ns() == 0.5 * MS
    left, right = p.add("right", frame(100))
    assert (left.data, right.data) == (100, 100) and p.paired == 1
    assert p.last_mismatch_ns == 0.5 * MS
    assert p.nearest_waiting_mismatch_ns() is None  # the left side has nothing waiting


def test_pair_order_does_not_depend_on_arrival():
    p = StereoPairer()
    p.add("right", frame(7))
    left, right = p.add("left", frame(7))
    assert left.stamp_ns == right.stamp_ns == 7 * MS


def test_approximate_pairs_within_the_tolerance_only():
    p = StereoPairer(tolerance_ns=2 * MS)
    p.add("left", frame(100))
    assert p.add("right", frame(103)) is None
    pair = p.add("right", frame(101.5))
    assert pair is not None and pair[1].data == 101.5


def test_older_frames_are_dropped_as_unpaired_once_a_newer_pair_forms():
    p = StereoPairer()
    p.add("left", frame(100))
    p.add("left", frame(200))
    p.add("right", frame(150))
    assert p.add("right", frame(200)) is not None
    assert p.dropped["unpaired"] == 2  # left 100 and right 150 can never pair now
    assert p.waiting() == {"left": 0, "right": 0}


def test_queue_overflow_drops_the_oldest():
    p = StereoPairer(queue_size=3)
    for t in range(5):
        p.add("left", frame(t))
    assert p.waiting()["left"] == 3 and p.dropped["unpaired"] == 2
    assert p.add("right", frame(1)) is None  # frame 1 was dropped
    assert p.add("right", frame(4)) is not None


def test_stale_frames_are_dropped_on_arrival():
    p = StereoPairer(max_age_ns=50 * MS)
    assert p.add("left", frame(100, received_ms=200)) is None
    assert p.dropped["stale"] == 1 and p.waiting()["left"] == 0
    p.add("left", frame(300, received_ms=310))
    assert p.add("right", frame(300, received_ms=320)) is not None
