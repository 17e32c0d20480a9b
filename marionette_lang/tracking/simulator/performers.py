"""Several performers filmed at once (issue 16): each figure wears its own garment, the garments' LED
ids are disjoint blocks, and one stream carries them all, as one controller reading every suit.

Each figure moves through its own motion, sampled at the same ticks; its LEDs are hidden by its
own body as `simulate_frames` hides them and, with occlusion, by every other performer's body
(capsules of their radius across the line of sight). Sensor noise and dropout are drawn once over
the whole set of LEDs, so the stream is deterministic for a seed. Each performer gets its own
`Truth`, holding its joints and its LEDs' columns (docs/simulate.md, "Several performers").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from marionette_lang.core.ir import Figure, Scene
from marionette_lang.runtime.fk import joint_angles, local_transforms, placement_matrix, world_transforms
from marionette_lang.runtime.inbetween import sample_figure
from marionette_lang.runtime.skeleton import skeleton
from marionette_lang.tracking.optics.camera import Rig, default_rig
from marionette_lang.tracking.simulator.leds import Garment, hidden_by, led_positions, visible
from marionette_lang.tracking.simulator.simulate import Truth, encode_stream, film, tick_times
from marionette_lang.tracking.wire.protocol import MAX_SAMPLES


def simulate_performers(scene: Scene, cast: Sequence[tuple[Figure, Garment]], rate: float = 120.0,
                        noise: float = 0.5, occlusion: bool = True, dropout: float = 0.0, seed: int = 0, *,
                        rig: Rig | None = None, seconds: float | None = None) -> tuple[bytes, list[Truth]]:
    """The protocol bytes of every figure in `cast` filmed together at `rate` Hz, and each one's truth.

    ValueError when two garments share an LED id or all of them need more than the protocol's 128."""
    ids = np.concatenate([wear.led_ids for _, wear in cast]) if cast else np.zeros(0, np.int64)
    if len(np.unique(ids)) != len(ids):
        shared = sorted({int(i) for i in ids if (ids == i).sum() > 1})
        raise ValueError(f"the garments share LED ids {', '.join(map(str, shared[:8]))}"
                         f"{' ...' if len(shared) > 8 else ''}: give each tracker its own `ids A..B` block")
    if len(ids) > MAX_SAMPLES:
        raise ValueError(f"{len(ids)} LEDs in all do not fit the protocol's {MAX_SAMPLES} samples a camera")
    rig = rig or default_rig()
    eyes = np.array([c.position for c in rig.cameras])
    t = tick_times(scene, rate, seconds)
    posed = []
    for fig, wear in cast:
        skel = skeleton(fig.body)
        seg_angles, root_at = sample_figure(fig, t)
        world = world_transforms(skel, local_transforms(skel, joint_angles(skel, seg_angles), root_at),
                                 placement_matrix(fig.at, fig.facing))
        points, _ = led_positions(fig.body, world, wear)
        posed.append((seg_angles, world, points))
    seen, by_others = [], []
    for k, ((fig, wear), (_, world, points)) in enumerate(zip(cast, posed, strict=True)):
        mine = visible(fig.body, world, eyes, wear, occlusion)
        others = np.zeros_like(mine)
        if occlusion:
            for j, ((other, _), (_, other_world, _)) in enumerate(zip(cast, posed, strict=True)):
                if j != k:
                    others |= hidden_by(other.body, other_world, points, eyes)
        seen.append(mine & ~others)
        by_others.append(others & mine)  # what only the other bodies hid
    every = np.concatenate([p for _, _, p in posed], axis=1)
    codes = film(every, np.concatenate(seen, axis=2), rig, noise, dropout, np.random.default_rng(seed))
    seconds_k = np.arange(len(t)) / rate
    data = encode_stream(np.arange(len(t)), np.round(seconds_k * 1e6).astype(np.int64), codes, ids)
    truths, at = [], 0
    for (fig, wear), (seg_angles, world, points), mine, hid in zip(cast, posed, seen, by_others, strict=True):
        cols = slice(at, at + wear.size)
        at += wear.size
        skel = skeleton(fig.body)
        truths.append(Truth(seconds_k, world[..., :3, 3], seg_angles, points, wear.segment, wear.group, mine,
                            codes[:, :, cols], tuple(s.name for s in fig.body.segments), skel.paths, wear.led_ids,
                            hid))
    return data, truths
