"""A take's place on its scene's timeline: the `.mtake` header's `sync` field and the clock that
puts the take's frames there while it is recorded (docs/recording.md, "In context, in sync").

The scene's clock is the take's own frames, not the wall clock: take frame k (k frame numbers after
the take's first, as `pipeline.regular` lays them out) is at scene frame `first + k * fps / rate`.
The recorder shows the scene by it and writes `first` in the header, so the compiler plays sample
k at the very frame the performer saw; nothing depends on when a window drew.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any

import numpy as np

from marionette_lang.core.ir import RecordedAt
from marionette_lang.tracking.wire.mtake import MtakeError

SYNC_VERSION = 1  # the `sync` object's own version: a reader ignores (and says so) one it does not know
_FIELDS: dict[str, type | tuple[type, ...]] = {"version": int, "scene": str, "figure": str, "first_frame": int,
                                              "fps": (int, float), "rate": (int, float), "count_in": (int, float),
                                              "from": int}


def recorded_at(header: dict[str, Any], where: str) -> tuple[RecordedAt | None, str]:
    """The take's place in its scene from its header, and a warning ("" for none). A take without
    `sync` (recorded before it existed, or without --scene) has no place; a `sync` of a later
    version is not read; one of this version with a field missing or mistyped is MtakeError."""
    sync = header.get("sync")
    if sync is None:
        return None, ""
    version = sync.get("version")
    if isinstance(version, int) and not isinstance(version, bool) and version > SYNC_VERSION:
        return None, (f"its scene sync is version {version}, this marionette reads version {SYNC_VERSION}: "
                      "it plays from frame 0 as a take recorded out of context")
    for name, kind in _FIELDS.items():
        value = sync.get(name)
        if not isinstance(value, kind) or isinstance(value, bool) or (
                isinstance(value, float) and not math.isfinite(value)):
            raise MtakeError(f"{where}: the take's header: sync '{name}' is missing or of the wrong type")
    if version != SYNC_VERSION or not sync["fps"] > 0 or not sync["rate"] > 0:
        raise MtakeError(f"{where}: the take's header: sync version {version}, fps {sync['fps']}, rate "
                         f"{sync['rate']}: damaged")
    return RecordedAt(sync["scene"], sync["figure"], sync["first_frame"], float(sync["fps"])), ""


class SceneClock:
    """The scene frame of the newest take frame, fed frame numbers by the recorder's hook; read from
    any thread (each read takes one snapshot). `start` is the scene frame where the count-in ends,
    so the take's first frame is at `start - round(count_in * fps)`: the count-in is recorded, and
    the scene plays its frames before `start` as a pre-roll (held at the scene's first frame)."""

    def __init__(self, scene: str, figure: str, start: int, fps: float, rate: float, count_in: float):
        self.scene, self.figure, self.start, self.fps, self.rate = scene, figure, start, fps, rate
        self.count_in = count_in
        self.first = start - round(count_in * fps)
        self._state: tuple[int, int] | None = None  # (first frame number, newest k): one tuple, swapped whole
        self._said: deque[str] = deque()
        self._left: int | None = None  # whole seconds of count-in last announced
        self._lock = threading.Lock()

    def header(self) -> dict[str, Any]:
        """The `.mtake` header's `sync` field."""
        return {"sync": {"version": SYNC_VERSION, "scene": self.scene, "figure": self.figure,
                         "first_frame": self.first, "fps": self.fps, "rate": self.rate, "count_in": self.count_in,
                         "from": self.start}}

    def feed(self, numbers: np.ndarray) -> None:
        """The frame numbers of a batch the recorder stored (the 32-bit counter wraps)."""
        if not len(numbers):
            return
        with self._lock:
            first = int(numbers[0]) if self._state is None else self._state[0]
            k = (int(numbers[-1]) - first) % (1 << 32)
            if self._state is None or k >= self._state[1]:  # a repeat or a step back does not turn time back
                self._state = (first, k)
            self._announce()

    @property
    def take_frame(self) -> int | None:
        """Frames since the take's first (None before it)."""
        state = self._state
        return None if state is None else state[1]

    @property
    def frame(self) -> float | None:
        """The scene frame of the newest take frame (None before the take's first)."""
        return self.frame_of(self.take_frame)

    def frame_of(self, k: int | None) -> float | None:
        """The scene frame of take frame k."""
        return None if k is None else self.first + k * self.fps / self.rate

    @property
    def counting(self) -> float:
        """Seconds of count-in left (the whole count-in before the first frame, 0 once it is over)."""
        return self.counting_at(self.take_frame)

    def counting_at(self, k: int | None) -> float:
        frame = self.frame_of(k)
        return self.count_in if frame is None else max((self.start - frame) / self.fps, 0.0)

    def messages(self) -> list[str]:
        """Lines for the terminal, once each: the count-in's seconds, then where recording begins."""
        return [self._said.popleft() for _ in range(len(self._said))]

    def _announce(self) -> None:
        left = math.ceil(self.counting - 1e-9)
        if left == self._left:
            return
        if self._left is None:
            self._said.append(f"take's first frame: scene `{self.scene}` frame {self.first}, count-in "
                              f"{self.count_in:g} s to frame {self.start}")
        self._left = left
        self._said.append(f"count-in {left}" if left > 0 else
                          f"recording `{self.figure}` in scene `{self.scene}` from frame {self.start}")
