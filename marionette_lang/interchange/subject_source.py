"""A subject calibration written as marionette source: a species with the fitted lengths, and a tracker
with the fitted markers.

The species states every segment's length and radius itself, and the root's rest translation, so it
compiles to the fitted body whatever the class's stature is (a species' own values are taken as written,
docs/language.md). Radii are the body's, not fitted: markers on the skin do not show them apart from
their own offsets. The tracker's `marker NAME on SEGMENT at X Y Z [weight W] [label "L"]` lines carry
the fitted offsets (a marker of weight 0, reported but not fitted, is written commented out: the
language's weights are positive); the residual report goes into comments, so the file says how well
it fitted.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from marionette_lang.runtime.solve.subject import SubjectFit

_NAME = re.compile(r"[a-z_][a-z0-9_]*\Z")


def subject_source(fit: SubjectFit, species_name: str, class_name: str, tracker_name: str, *,
                   labels: Sequence[str] | None = None, use: str | None = "std.human",
                   markers: bool = True) -> str:
    """The source text of `species SPECIES_NAME : CLASS_NAME { ... }` and, with `markers`, of
    `tracker TRACKER_NAME for CLASS_NAME { ... }`. Marker names are `fit.markers.names` made into
    identifiers (or `m1`, `m2`, ...); `labels` are the file labels that feed them. `use` is written as
    the file's `use` line (None: none)."""
    for what, name in (("species", species_name), ("class", class_name), ("tracker", tracker_name)):
        if not _NAME.match(name.split(".")[-1]):
            raise ValueError(f"{what} name {name!r} is not a lowercase identifier")
    body, mk = fit.body, fit.markers
    if labels is not None and len(labels) != len(mk):
        raise ValueError(f"{len(labels)} labels for {len(mk)} markers")
    out = ["marionette 1"]
    if use:
        out.append(f"use {use}")
    frames = len(fit.angles)
    out += ["", f"# Subject calibration from {frames} frames: marker residual RMS {_mm(fit.rms)}, max {_mm(fit.max)}.",
            "# Scale factors (fitted length / nominal), each with its standard deviation:"]
    for names, scale, sd in zip(fit.groups, fit.group_scales, fit.group_sd, strict=True):
        out.append(f"#   {scale:.4f} +- {sd:.4f}  {' '.join(names)}")
    out.append("# Radii are the model's, not fitted.")
    out.append(f"species {species_name} : {class_name} {{")
    x, y, z = body.root_at
    out.append(f"  root rest at {_cm(x)} {_cm(y)} {_cm(z)}")
    width = max(len(s.name) for s in body.segments)
    for seg in body.segments:
        if seg.parent >= 0:
            out.append(f"  segment {seg.name:<{width}} length {_cm(seg.length)} radius {_cm(seg.radius)}")
    out.append("}")
    if markers:
        out += ["", f"tracker {tracker_name} for {class_name} {{"]
        names = _identifiers(mk.names or tuple(f"m{k + 1}" for k in range(len(mk))))
        for k, name in enumerate(names):
            seg = body.segments[int(mk.segments[k])].name
            line = f"  marker {name} on {seg} at {' '.join(_mm(v) for v in mk.offsets[k])}"
            if mk.weights[k] == 0.0:  # reported, not fitted; the language's weights are positive
                line = "  # " + line[2:] + "  (weight 0)"
            elif mk.weights[k] != 1.0:
                line += f" weight {_number(float(mk.weights[k]))}"
            if labels is not None:
                line += ' label "' + labels[k].replace("\\", "\\\\").replace('"', '\\"') + '"'
            rms = fit.marker_rms[k]
            out.append(line + (f"  # RMS {_mm(rms)}, sd {_mm(fit.offset_sd[k])}" if np.isfinite(rms) else "  # unseen"))
        out.append("}")
    return "\n".join(out) + "\n"


def _identifiers(names: Sequence[str]) -> list[str]:
    """Each name lowercased, every run outside [a-z0-9_] made `_`, a leading digit prefixed, clashes numbered."""
    out: list[str] = []
    taken: set[str] = set()
    for raw in names:
        base = re.sub(r"[^a-z0-9_]+", "_", raw.lower()).strip("_") or "m"
        if base[0].isdigit():
            base = "m" + base
        name, n = base, 1
        while name in taken:
            n += 1
            name = f"{base}_{n}"
        taken.add(name)
        out.append(name)
    return out


def _number(value: float, places: int = 4) -> str:
    text = f"{value:.{places}f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _cm(metres: float) -> str:
    return _number(100 * metres) + "cm"  # 1 micrometre


def _mm(metres: float) -> str:
    return _number(1000 * metres, 2) + "mm"  # 10 micrometres
