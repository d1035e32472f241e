"""The run's 3D scene in Foxglove's well-known schemas, written to the log at 50 Hz.

- ``/tf``: ``foxglove.FrameTransform`` parent "base" -> child "top" from a pose
  ``[x, y, z, alpha, beta, gamma]`` with ``R = Rx(alpha) Ry(beta) Rz(gamma)``, i.e. scipy's
  *intrinsic* ``from_euler("XYZ", [alpha, beta, gamma])`` (intrinsic rotations compose by
  right-multiplication: Rx, then about the new y, then about the newest z).
- ``/scene``: ``foxglove.SceneUpdate`` with one entity "legs": six line primitives from
  the base joints to the top joints (points in the base = world frame), each coloured by
  its force on a diverging scale (blue = pulling/negative, grey 0, red = pushing/positive).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp

TF_TOPIC = "/tf"
SCENE_TOPIC = "/scene"


def _timestamp(time_ns: int) -> Timestamp:
    sec, nsec = divmod(int(time_ns), 1_000_000_000)
    return Timestamp(seconds=sec, nanos=nsec)


def pose_quaternion(pose: Sequence[float]) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` of ``R = Rx(alpha) Ry(beta) Rz(gamma)`` for a pose
    ``[x, y, z, alpha, beta, gamma]`` (scipy intrinsic "XYZ"): q = q_x(alpha) q_y(beta) q_z(gamma),
    in closed form (it runs in the bridge loop; scipy's Rotation costs 25 us a call)."""
    sa, ca = math.sin(0.5 * pose[3]), math.cos(0.5 * pose[3])
    sb, cb = math.sin(0.5 * pose[4]), math.cos(0.5 * pose[4])
    sg, cg = math.sin(0.5 * pose[5]), math.cos(0.5 * pose[5])
    return np.array([sa * cb * cg + ca * sb * sg, ca * sb * cg - sa * cb * sg,
                     ca * cb * sg + sa * sb * cg, ca * cb * cg - sa * sb * sg])


def frame_transform(pose: Sequence[float], time_ns: int, parent: str = "base",
                    child: str = "top") -> FrameTransform:
    """foxglove.FrameTransform parent -> child for a pose [x, y, z, alpha, beta, gamma]."""
    if len(pose) != 6:
        raise ValueError(f"pose needs 6 values [x, y, z, alpha, beta, gamma], got {len(pose)}")
    qx, qy, qz, qw = (float(v) for v in pose_quaternion(pose))
    return FrameTransform(
        timestamp=_timestamp(time_ns), parent_frame_id=parent, child_frame_id=child,
        translation=Vector3(x=float(pose[0]), y=float(pose[1]), z=float(pose[2])),
        rotation=Quaternion(x=qx, y=qy, z=qz, w=qw))


_GREY = np.array([0.75, 0.75, 0.75])
_RED = np.array([0.85, 0.10, 0.10])
_BLUE = np.array([0.10, 0.30, 0.90])


def force_colors(forces, scale: float) -> np.ndarray:
    """RGBA in [0, 1], shape (..., 4), of forces on a diverging scale: -scale blue, 0 grey,
    +scale red (clipped); a non-finite force is magenta."""
    f = np.asarray(forces, dtype=float)
    t = np.clip(np.nan_to_num(f / scale if scale > 0 else 0.0 * f), -1.0, 1.0)[..., None]
    rgb = _GREY + np.abs(t) * (np.where(t >= 0, _RED, _BLUE) - _GREY)
    rgb[~np.isfinite(f)] = (1.0, 0.0, 1.0)
    return np.concatenate([rgb, np.ones(rgb.shape[:-1] + (1,))], axis=-1)


def legs_scene_update(base_points: Sequence[Sequence[float]],
                      top_points: Sequence[Sequence[float]], forces: Sequence[float],
                      time_ns: int, *, force_scale: float, frame_id: str = "base",
                      thickness: float = 0.02, entity_id: str = "legs") -> SceneUpdate:
    """foxglove.SceneUpdate: one entity with a line per leg, base joint -> top joint.

    ``base_points``/``top_points``: n x 3 joint positions in ``frame_id`` (the base = world
    frame), ``forces``: n values coloured by :func:`force_colors` on ``force_scale``.
    """
    base = np.asarray(base_points, dtype=float)
    top = np.asarray(top_points, dtype=float)
    f = np.asarray(forces, dtype=float).reshape(-1)
    if base.ndim != 2 or base.shape[1] != 3 or top.shape != base.shape or f.shape[0] != base.shape[0]:
        raise ValueError(f"legs_scene_update needs n x 3 base and top points and n forces, "
                         f"got {base.shape}, {top.shape}, {f.shape}")
    lines = []
    for b, t, (r, g, bl, a) in zip(base.tolist(), top.tolist(), force_colors(f, force_scale).tolist()):
        lines.append(LinePrimitive(
            type=LinePrimitive.LINE_LIST, thickness=thickness, scale_invariant=False,
            points=[Point3(x=b[0], y=b[1], z=b[2]), Point3(x=t[0], y=t[1], z=t[2])],
            color=Color(r=r, g=g, b=bl, a=a)))
    entity = SceneEntity(timestamp=_timestamp(time_ns), frame_id=frame_id, id=entity_id,
                         lines=lines)
    return SceneUpdate(entities=[entity])
