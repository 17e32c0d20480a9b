"""Python's cyclic garbage collector, paused while the front end runs.

The front end builds a large graph that only grows until the IR is out: lark's trees and tokens,
declarations, frozen IR nodes. None of it forms reference cycles, so reference counting frees it
all; but the collector, triggered by allocation counts, walks the whole growing graph again and
again. On bench row (c)'s 32,553-line source that was about 40% of the front end's time. mypy tunes
its collector for the same reason. Automatic collection resumes when the outermost `paused` block
ends, and its next pass finds any cycle made meanwhile.
"""

from __future__ import annotations

import gc
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_depth = 0  # nested or concurrent `paused` blocks (the language server compiles on threads)
_resume = False  # whether the outermost block found the collector enabled


@contextmanager
def paused() -> Iterator[None]:
    """Automatic collection off for the block; re-entrant, and the collector is turned back on only
    if it was on when the first block began."""
    global _depth, _resume
    try:
        with _lock:  # counted before the collector is touched: an interrupt anywhere here still resumes it
            _depth += 1
            if _depth == 1:
                _resume = gc.isenabled()
                gc.disable()
        yield
    finally:
        with _lock:
            _depth -= 1
            if _depth == 0 and _resume:
                gc.enable()
