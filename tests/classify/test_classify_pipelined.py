"""run_pipelined: order, completeness, bounded queue, and errors from either side."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from ovrecon.classify import run_pipelined
from ovrecon.errors import InvalidValueError


@pytest.mark.parametrize("n, batch_size", [(0, 3), (1, 3), (10, 3), (12, 4), (7, 1), (5, 50)])
def test_order_and_completeness(n, batch_size):
    rng = np.random.default_rng(n)
    delays = rng.uniform(0, 0.002, n)
    sizes = []

    def produce():
        for k in range(n):
            time.sleep(delays[k])
            yield k

    def consume(batch):
        sizes.append(len(batch))
        time.sleep(0.001)
        return [10 * x for x in batch]

    assert run_pipelined(produce(), consume, batch_size) == [10 * k for k in range(n)]
    assert sum(sizes) == n and all(s <= batch_size for s in sizes)
    assert all(s == batch_size for s in sizes[:-1])


def test_array_outputs_and_runs_producer_in_another_thread():
    seen = set()

    def produce():
        for k in range(5):
            seen.add(threading.get_ident())
            yield k

    out = run_pipelined(produce(), lambda b: np.asarray(b, float)[:, None] * [1.0, 2.0], 2)
    np.testing.assert_array_equal(np.stack(out), [[k, 2 * k] for k in range(5)])
    assert threading.get_ident() not in seen


def test_producer_runs_at_most_the_queue_bound_ahead():
    produced = []
    ahead = []

    def produce():
        for k in range(40):
            produced.append(k)
            yield k

    def consume(batch):
        time.sleep(0.005)
        ahead.append(len(produced) - (batch[-1] + 1))
        return batch

    run_pipelined(produce(), consume, batch_size=2, max_queued=3)
    # queued (3) + one item the producer holds while blocked on put.
    assert max(ahead) <= 4


def test_producer_error_is_raised_in_caller():
    def produce():
        yield 1
        raise RuntimeError("segmentation failed on CAM_BACK")

    with pytest.raises(RuntimeError, match="segmentation failed on CAM_BACK"):
        run_pipelined(produce(), lambda b: b, 1)


def test_consumer_error_stops_producer():
    produced = []

    def produce():
        for k in range(1000):
            produced.append(k)
            yield k

    def consume(batch):
        raise ValueError("model exploded")

    with pytest.raises(ValueError, match="model exploded"):
        run_pipelined(produce(), consume, batch_size=2, max_queued=2)
    time.sleep(0.2)
    assert len(produced) < 20


def test_bad_arguments():
    with pytest.raises(InvalidValueError, match=r"batch_size: must be >= 1, got 0"):
        run_pipelined(iter([]), lambda b: b, 0)
    with pytest.raises(InvalidValueError, match=r"consume_batch: returned 1 outputs for a batch of 2 items"):
        run_pipelined(iter([1, 2]), lambda b: b[:1], 2)
