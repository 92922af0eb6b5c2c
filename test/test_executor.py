"""The nodes' executor (runner.PoolExecutor) submits a queued callback once, where rclpy's re-submits it."""

import collections
import threading

import pytest
import rclpy
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.executors import MultiThreadedExecutor

from cyl_locator.nodes.runner import PoolExecutor


def submissions(executor_type: type) -> collections.Counter:
    """How often each task was handed to the pool while the pool's one thread was held by a callback."""
    rclpy.init()  # the default context: the test clients of this process have their own
    node = rclpy.create_node("executor_probe")
    executor = executor_type(num_threads=1)
    release = threading.Event()
    timer = node.create_timer(0.01, lambda: release.wait(5.0), callback_group=ReentrantCallbackGroup())
    executor.add_node(node)
    submitted = collections.Counter()
    submit = executor._executor.submit

    def counting(fn: object, *args: object) -> object:
        submitted[id(fn)] += 1
        return submit(fn, *args)

    executor._executor.submit = counting
    try:
        for _ in range(200):  # the first tick holds the thread; the next waits in the queue
            executor.spin_once(timeout_sec=0.02)
    finally:
        release.set()
        node.destroy_timer(timer)
        for _ in range(20):  # the queued ticks run (and find the timer gone) before the executor goes
            executor.spin_once(timeout_sec=0.01)
        executor.shutdown(timeout_sec=5.0)
        node.destroy_node()
        rclpy.shutdown()
    return submitted


@pytest.mark.filterwarnings("ignore:MultiThreadedExecutor is used with a single thread")
def test_a_queued_callback_is_submitted_once():
    submitted = submissions(PoolExecutor)
    assert len(submitted) >= 2 and set(submitted.values()) == {1}, submitted


@pytest.mark.filterwarnings("ignore:MultiThreadedExecutor is used with a single thread")
def test_rclpys_own_executor_resubmits_it():  # what PoolExecutor is for (rclpy 7.1, Jazzy)
    assert max(submissions(MultiThreadedExecutor).values()) > 10
