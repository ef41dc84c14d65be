"""A MuJoCo scene in Foxglove: every body's geoms as SceneEntity primitives, posed by FrameTransforms.

Frames (world ``w`` of a rollout; several worlds stand side by side, ``spacing`` m apart along y):

    table  ->  world<w>            (0, w * spacing, 0): that world's origin (its table frame)
    world<w>  ->  world<w>/<body>  the body's pose from MuJoCo (xpos, xquat), one per body with geoms

:func:`body_entities` gives one frame-locked entity per body (id and frame ``world<w>/<body>``):
boxes as cubes, spheres/ellipsoids as spheres, cylinders as cylinders, capsules as a cylinder and two
spheres, planes as thin cubes and meshes (the task objects' hulls) as triangle lists of the model's
own mesh. Geoms MuJoCo would not draw by default (group >= 3, or alpha 0) are left out.
"""

from __future__ import annotations

import numpy as np

from trackrl_core.foxglove import _timestamp

DRAWN_GROUPS = 3   # MuJoCo's viewer shows geom groups 0-2 by default


def body_name(model, b: int) -> str:
    return model.body(b).name or f"body{b}"


def body_frame(model, w: int, b: int) -> str:
    return f"world{w}" if b == 0 else f"world{w}/{body_name(model, b)}"


def _pose(msg, pos, quat) -> None:
    msg.position.x, msg.position.y, msg.position.z = (float(v) for v in pos)
    msg.orientation.w, msg.orientation.x, msg.orientation.y, msg.orientation.z = (float(v) for v in quat)


def _color(msg, rgba) -> None:
    msg.r, msg.g, msg.b, msg.a = (float(v) for v in rgba)


def _rotate(quat, v) -> np.ndarray:
    import mujoco

    out = np.zeros(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, np.float64), np.asarray(quat, np.float64))
    return out


def add_geom(ent, model, g: int) -> None:
    """Geom ``g`` (in its body's frame) as primitives of SceneEntity ``ent``."""
    import mujoco

    T = mujoco.mjtGeom
    kind, size = int(model.geom_type[g]), np.asarray(model.geom_size[g], np.float64)
    pos, quat, rgba = model.geom_pos[g], model.geom_quat[g], model.geom_rgba[g]
    if kind == T.mjGEOM_MESH and model.geom_dataid[g] < 0:
        return
    if kind == T.mjGEOM_BOX or kind == T.mjGEOM_PLANE:
        if kind == T.mjGEOM_PLANE and (size[0] <= 0 or size[1] <= 0):   # infinite plane: nothing to draw
            return
        c = ent.cubes.add()
        _pose(c.pose, pos, quat)
        c.size.x, c.size.y, c.size.z = 2 * size[0], 2 * size[1], (2 * size[2] if kind == T.mjGEOM_BOX else 1e-3)
        _color(c.color, rgba)
    elif kind in (T.mjGEOM_SPHERE, T.mjGEOM_ELLIPSOID):
        s = ent.spheres.add()
        _pose(s.pose, pos, quat)
        dims = [size[0]] * 3 if kind == T.mjGEOM_SPHERE else size
        s.size.x, s.size.y, s.size.z = (2 * float(v) for v in dims)
        _color(s.color, rgba)
    elif kind in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE):
        c = ent.cylinders.add()
        _pose(c.pose, pos, quat)
        c.size.x = c.size.y = 2 * size[0]
        c.size.z = 2 * size[1]
        c.bottom_scale = c.top_scale = 1.0
        _color(c.color, rgba)
        if kind == T.mjGEOM_CAPSULE:   # the two caps
            for sign in (-1.0, 1.0):
                s = ent.spheres.add()
                _pose(s.pose, np.asarray(pos) + _rotate(quat, [0.0, 0.0, sign * size[1]]), quat)
                s.size.x = s.size.y = s.size.z = 2 * size[0]
                _color(s.color, rgba)
    elif kind == T.mjGEOM_MESH:
        m = int(model.geom_dataid[g])
        v0, nv = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
        f0, nf = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
        tri = ent.triangles.add()
        _pose(tri.pose, pos, quat)
        for p in model.mesh_vert[v0:v0 + nv]:
            pt = tri.points.add()
            pt.x, pt.y, pt.z = (float(x) for x in p)
        tri.indices.extend(int(i) for i in model.mesh_face[f0:f0 + nf].reshape(-1))
        _color(tri.color, rgba)


def drawn_geoms(model, b: int) -> list[int]:
    return [g for g in range(int(model.body_geomadr[b]), int(model.body_geomadr[b] + model.body_geomnum[b]))
            if model.geom_group[g] < DRAWN_GROUPS and model.geom_rgba[g][3] > 0] if model.body_geomnum[b] else []


def drawn_bodies(model) -> list[int]:
    return [b for b in range(model.nbody) if drawn_geoms(model, b)]


def body_entities(model, w: int, bodies, t_ns: int):
    """A ``foxglove.SceneUpdate``: one frame-locked entity per body in ``bodies`` of world ``w``."""
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    upd = SceneUpdate()
    for b in bodies:
        ent = upd.entities.add()
        ent.timestamp.CopyFrom(_timestamp(t_ns))
        ent.frame_id = ent.id = body_frame(model, w, b)
        ent.frame_locked = True
        for g in drawn_geoms(model, b):
            add_geom(ent, model, g)
    return upd


def frame_transforms(model, xpos: dict[int, np.ndarray], xquat: dict[int, np.ndarray], spacing: float,
                     bodies, t_ns: int):
    """A ``foxglove.FrameTransforms``: table -> world<w> and world<w> -> world<w>/<body> for each world
    ``w`` in ``xpos`` ({w: [nbody, 3]}; ``xquat`` {w: [nbody, 4]} w x y z)."""
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms

    msg = FrameTransforms()
    stamp = _timestamp(t_ns)

    def add(parent, child, pos, quat):
        tf = msg.transforms.add()
        tf.timestamp.CopyFrom(stamp)
        tf.parent_frame_id, tf.child_frame_id = parent, child
        tf.translation.x, tf.translation.y, tf.translation.z = (float(v) for v in pos)
        tf.rotation.w, tf.rotation.x, tf.rotation.y, tf.rotation.z = (float(v) for v in quat)

    for w in sorted(xpos):
        add("table", f"world{w}", (0.0, w * spacing, 0.0), (1.0, 0.0, 0.0, 0.0))
        for b in bodies:
            if b:
                add(f"world{w}", body_frame(model, w, b), xpos[w][b], xquat[w][b])
    return msg
