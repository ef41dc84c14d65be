"""Foxglove message builders shared by every stage that writes visualisation channels.

Messages are ``foxglove_schemas_protobuf`` objects; write them with
:meth:`trackrl_core.artifacts.ArtifactWriter.write_proto` (``log_time_ns`` = the message timestamp).
Positions are metres in ``frame_id`` (trackrl uses ``"table"``, :mod:`data_pipeline.frames`).

    scene_update(t_ns, {"hand": (tips [6, 3], (1, .3, .2, 1))}, sphere_size=0.015)
    point_cloud(t_ns, cloud [n, 3])
"""

from __future__ import annotations

import numpy as np

Rgba = tuple[float, float, float, float]

# The robot's mapped fingertips kʳ and Π_h's predictions k̂ʰ, in every viewer and video.
FINGERTIPS_RGBA: Rgba = (0.2, 0.45, 1.0, 1.0)
PREDICTION_RGBA: Rgba = (1.0, 0.55, 0.1, 0.9)

# A few distinct colours for objects/entities, cycled by index.
PALETTE: tuple[Rgba, ...] = ((0.12, 0.47, 0.71, 1.0), (1.0, 0.50, 0.05, 1.0),
                             (0.17, 0.63, 0.17, 1.0), (0.84, 0.15, 0.16, 1.0),
                             (0.58, 0.40, 0.74, 1.0), (0.55, 0.34, 0.29, 1.0))


def _timestamp(t_ns: int):
    from google.protobuf.timestamp_pb2 import Timestamp

    ts = Timestamp()
    ts.FromNanoseconds(int(t_ns))
    return ts


def scene_update(timestamp_ns: int, points_by_entity: dict[str, tuple[np.ndarray, Rgba]],
                 sphere_size: float = 0.01, frame_id: str = "table", *,
                 sizes: dict[str, float] | None = None, delete_all: bool = False):
    """A ``foxglove.SceneUpdate`` with one SceneEntity per key: a sphere at each of its points.

    ``sizes`` overrides the sphere diameter per entity. ``delete_all`` first removes every entity
    (use at the start of a new episode so entities of the previous one do not linger)."""
    from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    upd = SceneUpdate()
    if delete_all:
        d = upd.deletions.add()
        d.timestamp.CopyFrom(_timestamp(timestamp_ns))
        d.type = SceneEntityDeletion.ALL
    for name, (points, rgba) in points_by_entity.items():
        ent = upd.entities.add()
        ent.timestamp.CopyFrom(_timestamp(timestamp_ns))
        ent.frame_id = frame_id
        ent.id = name
        size = (sizes or {}).get(name, sphere_size)
        for p in np.asarray(points, dtype=np.float64).reshape(-1, 3):
            s = ent.spheres.add()
            s.pose.position.x, s.pose.position.y, s.pose.position.z = (float(v) for v in p)
            s.pose.orientation.w = 1.0
            s.size.x = s.size.y = s.size.z = size
            s.color.r, s.color.g, s.color.b, s.color.a = rgba
    return upd


def point_cloud(timestamp_ns: int, points: np.ndarray, frame_id: str = "table"):
    """A ``foxglove.PointCloud`` of float32 x, y, z points."""
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud

    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 3))
    msg = PointCloud(frame_id=frame_id, point_stride=12, data=pts.tobytes())
    msg.timestamp.CopyFrom(_timestamp(timestamp_ns))
    msg.pose.orientation.w = 1.0
    for i, name in enumerate("xyz"):
        msg.fields.add(name=name, offset=4 * i, type=PackedElementField.FLOAT32)
    return msg
