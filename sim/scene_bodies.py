"""PyBullet bodies of scene objects (the PyBullet side of :class:`sim.scene_model.SceneObject`).

The body frame is the object frame; poses in the PyBullet world frame ``fr3_link0``.
"""

from __future__ import annotations

from emp_core.exceptions import InvalidInputError

from .scene_model import SceneObject

__all__ = ["create_object_body"]


def create_object_body(client: int, obj: SceneObject) -> int:
    """Create the PyBullet body of ``obj`` at its scene pose in client ``client``; its body id.

    Box, compound (a rigid union of boxes) or mesh (concave triangle mesh if static), with the
    object's mass, colour, lateral friction and optional texture.
    """
    import pybullet as pb

    c = client
    rgba = obj.color.tolist()
    if obj.shape == "box":
        half = (obj.size / 2.0).tolist()
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c
        )
    elif obj.shape == "compound":
        n = len(obj.parts)
        halves = [(p.size / 2.0).tolist() for p in obj.parts]
        positions = [p.pose[:3].tolist() for p in obj.parts]
        orientations = [p.pose[3:].tolist() for p in obj.parts]
        col = pb.createCollisionShapeArray(
            [pb.GEOM_BOX] * n,
            halfExtents=halves,
            collisionFramePositions=positions,
            collisionFrameOrientations=orientations,
            physicsClientId=c,
        )
        vis = pb.createVisualShapeArray(
            [pb.GEOM_BOX] * n,
            halfExtents=halves,
            visualFramePositions=positions,
            visualFrameOrientations=orientations,
            rgbaColors=[rgba] * n,
            physicsClientId=c,
        )
    else:  # mesh
        scale = obj.mesh_scale.tolist()
        flags = pb.GEOM_FORCE_CONCAVE_TRIMESH if obj.is_static else 0
        col = pb.createCollisionShape(
            pb.GEOM_MESH,
            fileName=str(obj.mesh_path),
            meshScale=scale,
            flags=flags,
            physicsClientId=c,
        )
        vis = pb.createVisualShape(
            pb.GEOM_MESH,
            fileName=str(obj.mesh_path),
            meshScale=scale,
            rgbaColor=rgba,
            physicsClientId=c,
        )
    if col < 0 or vis < 0:
        raise InvalidInputError(f"PyBullet could not create the shape of object {obj.name!r}")
    body = pb.createMultiBody(
        baseMass=obj.mass,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=obj.pose[:3].tolist(),
        baseOrientation=obj.pose[3:].tolist(),
        physicsClientId=c,
    )
    pb.changeDynamics(body, -1, lateralFriction=obj.friction, physicsClientId=c)
    if obj.texture_path is not None:
        tex = pb.loadTexture(str(obj.texture_path), physicsClientId=c)
        pb.changeVisualShape(
            body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c
        )
    return body
