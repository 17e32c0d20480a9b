"""Lambert shading of the cloud (issue 17; thesis chapter 6): one distant light on the points'
normals, with an ambient share. Pure numpy; the normals stay in their joints' frames and the light
is turned into each joint's frame instead (one 3-vector a joint, not a rotation a point).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from marionette_lang.core.ir import Light


def light_in_joints(world: np.ndarray, light: Light) -> np.ndarray:
    """(J, 3): the unit vector towards the light in each joint's frame, from (J, 4, 4) world transforms
    (R^T (-direction): a normal n in the joint's frame faces the light by n . this)."""
    towards = -np.asarray(light.direction, dtype=np.float64)
    return np.einsum("jik,i->jk", world[:, :3, :3], towards)


def lambert(normals: np.ndarray, runs: Sequence[tuple[int, int, int]], towards: np.ndarray, light: Light,
            out: np.ndarray | None = None) -> np.ndarray:
    """(N,) the light each point receives: ambient + (1 - ambient) * max(0, n . l), n its normal in
    its joint's frame, l `towards[joint]`; `runs` are the (start, stop, joint) runs of the points'
    joints (runtime.skinning.runs). Written into `out` when given (float32 or float64, (N,))."""
    result = np.empty(len(normals), dtype=np.float32) if out is None else out
    towards = towards.astype(result.dtype, copy=False)
    for start, stop, joint in runs:
        np.matmul(normals[start:stop], towards[joint], out=result[start:stop])
    np.maximum(result, 0.0, out=result)
    result *= 1.0 - light.ambient
    result += light.ambient
    return result


def lit_colours(colours: np.ndarray, received: np.ndarray, light: Light) -> np.ndarray:
    """(N, 3) linear colours lit: colour x the light's colour x what each point receives."""
    return colours * (received[:, None] * np.asarray(light.colour, dtype=colours.dtype))
