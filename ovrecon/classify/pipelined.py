"""Producer/consumer batching: a producer thread makes items while the caller's thread batches them through a model.

This is OVBEVSeg's SAM -> CLIP design: masks and crops are made on one side while CLIP
embeds the crops of earlier objects on the other. The producer is any iterator (a generator
doing the segmentation work); the consumer is a function of a batch of items.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterable, Sequence
from typing import Any, TypeVar

from ovrecon.errors import InvalidValueError

T = TypeVar("T")
_DONE = object()


class _ProducerFailed:
    def __init__(self, exc: BaseException):
        self.exc = exc


def run_pipelined(produce: Iterable[T], consume_batch: Callable[[list[T]], Sequence[Any]], batch_size: int,
                  max_queued: int | None = None) -> list[Any]:
    """Return the consumer's outputs for every produced item, in production order.

    `produce` is iterated in a background thread and its items go through a bounded queue
    (`max_queued`, default 2 * batch_size, so the producer runs at most that far ahead);
    `consume_batch` runs in the calling thread on lists of up to `batch_size` items and must
    return one output per item (a list, or an array whose rows are the outputs). An exception
    in either side stops both and is raised here.

    Args:
        produce: an iterable of items, e.g. a generator that segments and crops objects.
        consume_batch: maps a list of items to a sequence of the same length.
        batch_size: items per consumer call (>= 1).
        max_queued: queue bound (>= 1).
    """
    if int(batch_size) < 1:
        raise InvalidValueError(f"batch_size: must be >= 1, got {batch_size}")
    bound = int(max_queued) if max_queued is not None else 2 * int(batch_size)
    if bound < 1:
        raise InvalidValueError(f"max_queued: must be >= 1, got {max_queued}")
    items: queue.Queue = queue.Queue(maxsize=bound)
    stop = threading.Event()

    def put(obj) -> bool:
        while not stop.is_set():
            try:
                items.put(obj, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def producer() -> None:
        try:
            for item in produce:
                if not put(item):
                    return
            put(_DONE)
        except BaseException as exc:  # handed to the consumer thread, re-raised there
            put(_ProducerFailed(exc))

    thread = threading.Thread(target=producer, name="ovrecon-producer", daemon=True)
    thread.start()
    outputs: list[Any] = []
    batch: list[T] = []

    def flush() -> None:
        result = consume_batch(batch)
        if len(result) != len(batch):
            raise InvalidValueError(f"consume_batch: returned {len(result)} outputs for a batch of {len(batch)} items")
        outputs.extend(result[i] for i in range(len(batch)))
        batch.clear()

    try:
        while True:
            obj = items.get()
            if obj is _DONE:
                break
            if isinstance(obj, _ProducerFailed):
                raise obj.exc
            batch.append(obj)
            if len(batch) >= batch_size:
                flush()
        if batch:
            flush()
    finally:
        stop.set()
        thread.join(timeout=5.0)
    return outputs
