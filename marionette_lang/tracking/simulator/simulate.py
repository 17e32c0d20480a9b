"""The tracker simulator: a figure's motion filmed by the virtual rig and sent as the wire protocol.

It stands in for the garment, cameras and controller so the recorder and solver can be built and
tested without hardware: the figure moves through its motion resampled at the tracker's rate, its
LEDs are projected through `default_rig()` (lens non-linearity, Gaussian sensor noise, 12-bit codes),
hidden by the cone and by the body, and encoded in one vectorised pass (docs/simulate.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from marionette_lang.core.ir import Figure, Program, Scene
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking.optics.camera import MISSING, Rig, default_rig, quantize
from marionette_lang.tracking.simulator.leds import Garment, garment, led_positions, visible, worn
from marionette_lang.tracking.wire.protocol import MAX_SAMPLES, SYNC, VERSION, Frame, crc16, encode_frame


@dataclass(frozen=True, eq=False)
class Truth:
    """What the cameras filmed. Grid runs have no joints: `joints`/`angles` are empty, `leds` (1, N, 3)."""

    time: np.ndarray  # (F,) seconds from the first tick
    joints: np.ndarray  # (F, J, 3) world metres
    angles: np.ndarray  # (F, S, 3) segment angles, radians
    leds: np.ndarray  # (F, N, 3) world metres
    led_segment: np.ndarray  # (N,) segment index of each LED (-1 for grid lights)
    led_group: np.ndarray  # (N,) group index of each LED
    visible: np.ndarray  # (C, F, N) seen: every LED without occlusion; with it, inside the cone and unhidden
    codes: np.ndarray  # (C, F, N, 2) what was sent, MISSING where unseen
    segments: tuple[str, ...] = ()
    joint_paths: tuple[str, ...] = ()
    led_ids: np.ndarray | None = None  # (N,) the protocol id each LED was sent as (None: 0..N-1)
    hidden_by_others: np.ndarray | None = None  # (C, F, N) hidden by another performer's body (issue 16)

    def save(self, path: Path | BinaryIO) -> None:
        """The truth file (docs/simulate.md): plain arrays, names as unicode arrays; `path` may be
        an open binary file (the command writes it through `core.outputs.write_atomic`)."""
        ids = np.arange(self.leds.shape[1]) if self.led_ids is None else self.led_ids
        target = Path(path) if isinstance(path, str | Path) else path
        np.savez_compressed(target, format=np.array("marionette-truth"), version=np.array(1), time=self.time,
                            joints=self.joints, angles=self.angles, leds=self.leds, led_segment=self.led_segment,
                            led_group=self.led_group, led_ids=ids, visible=self.visible, codes=self.codes,
                            segments=np.array(self.segments, dtype=str),
                            joint_paths=np.array(self.joint_paths, dtype=str),
                            **({} if self.hidden_by_others is None else {"hidden_by_others": self.hidden_by_others}))


def tick_times(scene: Scene, rate: float, seconds: float | None = None) -> np.ndarray:
    """Fractional scene frames of each tick, t = start + k fps / rate, over the scene (or `seconds`)."""
    span = (scene.frame_count - 1) / scene.fps if seconds is None else seconds
    count = int(np.floor(span * rate + 1e-9)) + (1 if seconds is None else 0)
    return scene.start + np.arange(max(count, 1)) * scene.fps / rate


def film(points: np.ndarray, seen: np.ndarray, rig: Rig, noise: float, dropout: float,
         rng: np.random.Generator) -> np.ndarray:
    """(C, F, N, 2) codes of world points (F, N, 3) through the rig: noise, hiding, loss, 12 bits."""
    uv = rig.project(points)
    uv = uv + rng.normal(0.0, noise, uv.shape) if noise > 0 else uv
    lost = rng.random(seen.shape) < dropout if dropout > 0 else np.zeros(seen.shape, bool)
    uv[~seen | lost] = np.nan
    return quantize(uv)


def simulate_frames(scene: Scene, figure: Figure | str | None = None, rate: float = 120.0, noise: float = 0.5,
                    occlusion: bool = True, dropout: float = 0.0, seed: int = 0, *, rig: Rig | None = None,
                    seconds: float | None = None, wear: Garment | None = None) -> tuple[bytes, Truth]:
    """The protocol bytes of a figure filmed at `rate` Hz, and the truth. Deterministic for a seed."""
    fig = pick_figure(scene, figure)
    rig = rig or default_rig()
    t = tick_times(scene, rate, seconds)
    skel = skeleton(fig.body)
    seg_angles, root_at = sample_figure(fig, t)
    world = world_transforms(skel, local_transforms(skel, joint_angles(skel, seg_angles), root_at),
                             placement_matrix(fig.at, fig.facing))
    wear = wear or garment(fig.body)
    points, _ = led_positions(fig.body, world, wear)
    eyes = np.array([c.position for c in rig.cameras])
    seen = visible(fig.body, world, eyes, wear, occlusion)
    codes = film(points, seen, rig, noise, dropout, np.random.default_rng(seed))
    seconds_k = np.arange(len(t)) / rate
    data = encode_stream(np.arange(len(t)), np.round(seconds_k * 1e6).astype(np.int64), codes, wear.led_ids)
    truth = Truth(seconds_k, world[..., :3, 3], seg_angles, points, wear.segment, wear.group, seen, codes,
                  tuple(s.name for s in fig.body.segments), skel.paths, wear.led_ids)
    return data, truth


def grid_frames(rate: float = 120.0, noise: float = 0.5, dropout: float = 0.0, seed: int = 0, cycles: int = 10,
                rig: Rig | None = None, lights: np.ndarray | None = None) -> tuple[bytes, Truth]:
    """The calibration grid as LEDs: each cycle is ceil(N / 128) frames, frame k of a cycle carrying
    lights 128k..128k+127 as ids 0..127. Lights face +X with the same 120-degree cone."""
    rig = rig or default_rig()
    from marionette_lang.tracking.optics.calibrate import grid_lights  # scipy.optimize: only for --grid

    points = grid_lights() if lights is None else np.asarray(lights, dtype=np.float64)
    batches = -(-len(points) // MAX_SAMPLES)
    eyes = np.array([c.position for c in rig.cameras])
    to_eye = eyes[:, None] - points[None]
    cone = to_eye[..., 0] / np.linalg.norm(to_eye, axis=-1) >= np.cos(np.radians(60.0))
    seen = np.broadcast_to(cone[:, None], (len(eyes), cycles, len(points)))
    codes = film(np.broadcast_to(points, (cycles, *points.shape)), seen, rig, noise, dropout,
                 np.random.default_rng(seed))
    frames = []
    for k in range(cycles * batches):  # a few dozen frames; their sizes differ, so encoded one by one
        cycle, batch = divmod(k, batches)
        part = codes[:, cycle, batch * MAX_SAMPLES:(batch + 1) * MAX_SAMPLES]
        frames.append(encode_frame(Frame.from_codes(k, round(k * 1e6 / rate), part)))
    n = len(points)
    truth = Truth(np.arange(cycles * batches) / rate, np.zeros((0, 0, 3)), np.zeros((0, 0, 3)), points[None],
                  np.full(n, -1), np.arange(n) // MAX_SAMPLES, seen, codes)
    return b"".join(frames), truth


def encode_stream(number: np.ndarray, time_us: np.ndarray, codes: np.ndarray, ids: np.ndarray | None = None) -> bytes:
    """Frames of one layout at once: codes (C, F, N, 2), sample k sent as LED `ids[k]` (default k) in
    every camera; the same bytes as `encode_frame` of each frame (a test checks it), with only the CRC
    taken frame by frame."""
    cams, count, leds = codes.shape[:3]
    layout = np.dtype([("sync", "S2"), ("version", "u1"), ("length", "<u2"), ("cameras", "u1"), ("number", "<u4"),
                       ("time", "<u8"), ("counts", "u1", (cams,)), ("words", "<u4", (cams * leds,)),
                       ("crc", ">u2")])
    out = np.zeros(count, layout)
    out["sync"], out["version"], out["length"], out["cameras"] = SYNC, VERSION, layout.itemsize, cams
    out["number"], out["time"], out["counts"] = number % (1 << 32), time_us, leds
    c = np.moveaxis(codes, 0, 1).astype(np.uint32)  # (F, C, N, 2)
    unseen = (np.moveaxis(codes, 0, 1) == MISSING).any(-1)
    c[unseen] = 0
    ids = np.arange(leds, dtype=np.uint32) if ids is None else np.asarray(ids, dtype=np.uint32)
    out["words"] = (ids | unseen.astype(np.uint32) << 7 | c[..., 0] << 8 | c[..., 1] << 20).reshape(count, -1)
    raw = out.view(np.uint8).reshape(count, layout.itemsize)
    out["crc"] = [crc16(row) for row in raw[:, :-2]]
    return out.tobytes()


def frame_sizes(data: bytes) -> list[int]:
    """Each frame's length, read from its header (the encoder's own output, so no checks)."""
    sizes, at = [], 0
    while at < len(data):
        sizes.append(int.from_bytes(data[at + 3:at + 5], "little"))
        at += sizes[-1]
    return sizes


def write_paced(port: Any, data: bytes, rate: float, pace: bool = True) -> None:
    """Write frame after frame, each at its tick on time.monotonic (no pacing: all at once)."""
    if not pace:
        port.write(data)
        port.flush()
        return
    start, at = time.monotonic(), 0
    for k, size in enumerate(frame_sizes(data)):
        delay = start + k / rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        port.write(data[at:at + size])
        at += size
    port.flush()


def pick_figure(scene: Scene, figure: Figure | str | None) -> Figure:
    if isinstance(figure, Figure):
        return figure
    if figure is None and len(scene.figures) == 1:
        return scene.figures[0]
    for f in scene.figures:
        if f.name == figure:
            return f
    names = ", ".join(f.name for f in scene.figures)
    raise ValueError(f"scene `{scene.name}` has no figure `{figure}`; pick one with --figure (figures: {names})"
                     if figure else f"scene `{scene.name}` has {len(scene.figures)} figures; pick one with --figure "
                     f"(figures: {names})")


def tracker_garment(program: Program, scene: Scene, figure: str | None, name: str) -> Garment:
    """The garment tracker `name` declares, on the figure to be filmed (its class, or one it extends)."""
    from marionette_lang.tracking.solving.pipeline import named_tracker

    tracker, own = named_tracker(program, name)  # PipelineError is a ValueError
    fig = pick_figure(scene, figure)
    if tracker.class_name not in fig.body.lineage:
        raise ValueError(f"tracker `{name}` is for class {tracker.class_name}; figure `{fig.name}` is a "
                         f"{fig.body.class_name}")
    return worn(tracker.bound_to(own, fig.body), fig.body)
