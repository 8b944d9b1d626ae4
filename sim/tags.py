"""AprilTags and a pinhole camera in PyBullet (no ROS): textured tag plates and rendering.

* :func:`tag_image` draws a 36h11 tag (``cv2.aruco.generateImageMarker``) with a white border.
* :func:`attach_tags` / :func:`attach_tag_body` create one thin textured plate per tag in a
  PyBullet client, placed at ``tag2body`` on a body (or fixed in the world);
  :func:`attach_config_tags` does it for the objects of a scene named like the tag bodies of
  a :class:`~emp_perception.bodies.TagConfig`, plus the base reference cube. Plates are
  visual-only bodies (no mass, no collision); :meth:`TagAttachment.sync` moves them to the
  parent's current pose (call it before rendering; :func:`render_camera` does).
* :func:`render_camera` renders RGB with ``getCameraImage`` from OpenCV intrinsics and the
  optical-frame pose; :func:`projection_matrix_from_intrinsics`,
  :func:`intrinsics_from_projection_matrix` and :func:`view_matrix_from_camera_pose` convert
  between the OpenCV model and PyBullet's OpenGL matrices.

Conventions
-----------
* Intrinsics are OpenCV's: pixel ``(u, v)`` of a point ``(X, Y, Z)`` in the optical frame
  (``z`` forward, ``x`` right, ``y`` down) is ``(fx X / Z + cx, fy Y / Z + cy)``, pixel
  centres at integer coordinates (the image spans ``[-0.5, w - 0.5]``).
* OpenGL's camera frame has ``z`` backwards and ``y`` up: ``gl2optical = diag(1, -1, -1)``.
  PyBullet matrices are flattened column-major (16 floats).
* The tag frame is the one of :mod:`emp_perception.bodies` (``z`` out of the printed face).
  Each plate's printed face lies exactly in the tag's ``z = 0`` plane and the plate extends
  ``thickness`` behind it; place tags at least ~0.5 mm outside a body's visual surface so
  they are not hidden in it.
* Tags are rendered by PyBullet's TinyRenderer (DIRECT mode); a GUI client uses OpenGL.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError
from emp_core.geometry.rotations import (
    invert_transform,
    matrix_from_quaternion,
    quaternion_from_matrix,
)
from emp_perception.bodies import TagBody, TagConfig, TagSpec

__all__ = [
    "TAG_CELLS",
    "tag_image",
    "write_tag_assets",
    "TagAttachment",
    "attach_tags",
    "attach_tag_body",
    "add_tagged_box",
    "attach_config_tags",
    "degrade_image",
    "projection_matrix_from_intrinsics",
    "intrinsics_from_projection_matrix",
    "view_matrix_from_camera_pose",
    "project_points_gl",
    "render_camera",
    "GL2OPTICAL",
    "TINY_RENDERER_PIXEL_SHIFT",
]

TAG_CELLS = 8  # 36h11: 6x6 data cells + 1 black border cell each side
GL2OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])
GL2OPTICAL.setflags(write=False)
# TinyRenderer samples pixel (j, i) at OpenCV coordinates (j - 0.5, i + 0.5) instead of (j, i):
# rendered content appears shifted by (+0.5, -0.5) px. Measured with hard edges of a dark
# square at sub-pixel principal-point offsets (tests/test_tags.py re-checks it with tags);
# render_camera compensates by shifting the principal point it renders with.
TINY_RENDERER_PIXEL_SHIFT = (0.5, -0.5)

_ASSET_DIR: tempfile.TemporaryDirectory | None = None


def _asset_dir(asset_dir: str | Path | None) -> Path:
    global _ASSET_DIR
    if asset_dir is not None:
        p = Path(asset_dir)
        p.mkdir(parents=True, exist_ok=True)
        return p
    if _ASSET_DIR is None:
        _ASSET_DIR = tempfile.TemporaryDirectory(prefix="emp_tags_")
    return Path(_ASSET_DIR.name)


def tag_image(
    tag_id: int, *, pixels_per_cell: int = 16, border_cells: int = 2
) -> NDArray[np.uint8]:
    """Grey image (n, n) uint8 of a tag36h11 with a white border.

    Parameters
    ----------
    tag_id : int
        0..586.
    pixels_per_cell : int
        Texture resolution [px per tag cell].
    border_cells : int
        Width of the white quiet zone around the black square [cells].

    Returns
    -------
    (n, n) uint8 with ``n = (8 + 2 border_cells) pixels_per_cell``; the black square (the tag's
    nominal size) spans the central ``8 pixels_per_cell`` pixels.
    """
    import cv2

    if (
        isinstance(tag_id, bool)
        or not isinstance(tag_id, int | np.integer)
        or not 0 <= tag_id <= 586
    ):
        raise InvalidInputError(f"tag_id: expected an integer in 0..586, got {tag_id!r}")
    if pixels_per_cell < 1 or border_cells < 1:
        raise InvalidInputError("pixels_per_cell and border_cells must be >= 1")
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    side = TAG_CELLS * pixels_per_cell
    marker = cv2.aruco.generateImageMarker(dictionary, int(tag_id), side, borderBits=1)
    b = border_cells * pixels_per_cell
    return np.pad(marker, b, mode="constant", constant_values=255)


def _write_plate_obj(path: Path, outer: float, thickness: float) -> None:
    """A box plate: front face (z = 0) textured with the whole image, other faces white.

    UVs follow OpenGL (v = 0 is the image's bottom row), so the image appears upright with
    its top row at the plate's +y edge (checked by detecting rendered tags: ids and corner
    order come out right)."""
    h = 0.5 * outer
    t = thickness
    v = [
        (-h, -h, 0.0),
        (h, -h, 0.0),
        (h, h, 0.0),
        (-h, h, 0.0),
        (-h, -h, -t),
        (h, -h, -t),
        (h, h, -t),
        (-h, h, -t),
    ]
    lines = ["# EMP tag plate (generated)"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in v]
    # uv 1..4: image corners for the front face; uv 5: a white texel in the quiet zone.
    uv_front = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)]
    lines += [f"vt {a:.9g} {b:.9g}" for a, b in uv_front]
    lines.append("vt 0.02 0.02")
    lines += ["vn 0 0 1", "vn 0 0 -1", "vn 1 0 0", "vn -1 0 0", "vn 0 1 0", "vn 0 -1 0"]
    f = [
        "f 1/1/1 2/2/1 3/3/1",
        "f 1/1/1 3/3/1 4/4/1",  # front, counter-clockwise seen from +z
        "f 5/5/2 7/5/2 6/5/2",
        "f 5/5/2 8/5/2 7/5/2",  # back
        "f 2/5/3 6/5/3 7/5/3",
        "f 2/5/3 7/5/3 3/5/3",  # +x
        "f 1/5/4 4/5/4 8/5/4",
        "f 1/5/4 8/5/4 5/5/4",  # -x
        "f 4/5/5 3/5/5 7/5/5",
        "f 4/5/5 7/5/5 8/5/5",  # +y
        "f 1/5/6 5/5/6 6/5/6",
        "f 1/5/6 6/5/6 2/5/6",
    ]  # -y
    lines += f
    path.write_text("\n".join(lines) + "\n")


def write_tag_assets(
    tag: TagSpec,
    *,
    asset_dir: str | Path | None = None,
    pixels_per_cell: int = 16,
    border_cells: int = 2,
    thickness: float = 0.001,
) -> tuple[Path, Path]:
    """Write the plate mesh (OBJ with UVs) and texture (PNG) of one tag; return their paths.

    The plate's outer edge is ``size (8 + 2 border_cells) / 8`` [m]; files are cached by
    (id, size, resolution) in ``asset_dir`` (default: a temporary directory of the process).
    """
    import cv2

    d = _asset_dir(asset_dir)
    outer = tag.size * (TAG_CELLS + 2 * border_cells) / TAG_CELLS
    key = f"{outer:.6f}_{thickness:.6f}"
    obj = d / f"tag_plate_{key}.obj"
    if not obj.is_file():
        _write_plate_obj(obj, outer, thickness)
    png = d / f"tag36h11_{tag.id:03d}_{pixels_per_cell}_{border_cells}.png"
    if not png.is_file():
        img = tag_image(tag.id, pixels_per_cell=pixels_per_cell, border_cells=border_cells)
        cv2.imwrite(str(png), img)
    return obj, png


def _pose_to_T(position: Sequence[float], orientation: Sequence[float]) -> NDArray[np.float64]:
    T = np.eye(4)
    T[:3, :3] = matrix_from_quaternion(np.asarray(orientation, dtype=float))
    T[:3, 3] = position
    return T


@dataclass
class TagAttachment:
    """Tag plates of one parent (a body link, or the world) in one PyBullet client.

    Attributes
    ----------
    client : int
        PyBullet physics client id.
    parent_body : int
        Body unique id the plates follow, or -1 for plates fixed in the world.
    parent_link : int
        Link index (-1: the base; its frame is the one ``getBasePositionAndOrientation``
        reports, i.e. the base's inertial frame).
    plate_ids : list of int
        Body ids of the plates, one per tag.
    tag2parent : list of (4, 4)
        Plate (= tag) frame in the parent frame.
    tag_ids : list of int
    """

    client: int
    parent_body: int
    parent_link: int
    plate_ids: list[int] = field(default_factory=list)
    tag2parent: list[NDArray[np.float64]] = field(default_factory=list)
    tag_ids: list[int] = field(default_factory=list)
    parent2world_fixed: NDArray[np.float64] | None = None

    def parent2world(self) -> NDArray[np.float64]:
        """(4, 4) current parent frame in the world."""
        import pybullet as pb

        if self.parent_body < 0:
            return np.eye(4) if self.parent2world_fixed is None else self.parent2world_fixed
        if self.parent_link < 0:
            pos, orn = pb.getBasePositionAndOrientation(
                self.parent_body, physicsClientId=self.client
            )
        else:
            st = pb.getLinkState(
                self.parent_body,
                self.parent_link,
                computeForwardKinematics=True,
                physicsClientId=self.client,
            )
            pos, orn = st[4], st[5]
        return _pose_to_T(pos, orn)

    def sync(self, parent2world: npt.ArrayLike | None = None) -> None:
        """Move the plates to the parent's current pose (or to ``parent2world`` (4, 4) if given)."""
        import pybullet as pb

        P = self.parent2world() if parent2world is None else np.asarray(parent2world, dtype=float)
        for pid, T in zip(self.plate_ids, self.tag2parent, strict=True):
            W = P @ T
            pb.resetBasePositionAndOrientation(
                pid,
                W[:3, 3].tolist(),
                quaternion_from_matrix(W[:3, :3]).tolist(),
                physicsClientId=self.client,
            )

    def tag2world(self) -> dict[int, NDArray[np.float64]]:
        """Current (4, 4) tag frames in the world, by tag id (after :meth:`sync`)."""
        P = self.parent2world()
        return {i: P @ T for i, T in zip(self.tag_ids, self.tag2parent, strict=True)}

    def remove(self) -> None:
        """Delete the plates from the client."""
        import pybullet as pb

        for pid in self.plate_ids:
            pb.removeBody(pid, physicsClientId=self.client)
        self.plate_ids.clear()
        self.tag2parent.clear()
        self.tag_ids.clear()


def attach_tags(
    client: int,
    body_id: int,
    tags: Iterable[TagSpec],
    *,
    link_index: int = -1,
    body2parent: npt.ArrayLike | None = None,
    parent2world: npt.ArrayLike | None = None,
    asset_dir: str | Path | None = None,
    pixels_per_cell: int = 16,
    border_cells: int = 2,
    thickness: float = 0.001,
) -> TagAttachment:
    """Create textured plates for ``tags`` on a body (or fixed in the world).

    Parameters
    ----------
    client : int
        PyBullet physics client id.
    body_id : int
        Body the tags ride on, or -1 for tags fixed in the world (then ``parent2world``
        (4, 4) places them; identity by default).
    tags : iterable of TagSpec
        ``tag2body`` of each is expressed in the *tag body* frame.
    link_index : int
        Link of ``body_id`` the tags ride on (-1: base).
    body2parent : (4, 4), optional
        Tag-body frame in the PyBullet parent frame (the base's inertial frame for
        ``link_index = -1``), if they differ; identity by default.
    asset_dir, pixels_per_cell, border_cells, thickness
        See :func:`write_tag_assets`.

    Returns
    -------
    TagAttachment
        Already synchronised to the parent's current pose.
    """
    import pybullet as pb

    B = np.eye(4) if body2parent is None else np.asarray(body2parent, dtype=float)
    if B.shape != (4, 4):
        raise InvalidInputError(f"body2parent: expected shape (4, 4), got {B.shape}")
    fixed = None if parent2world is None else np.array(parent2world, dtype=float)
    att = TagAttachment(
        client=client,
        parent_body=int(body_id),
        parent_link=int(link_index),
        parent2world_fixed=fixed,
    )
    for tag in tags:
        obj, png = write_tag_assets(
            tag,
            asset_dir=asset_dir,
            pixels_per_cell=pixels_per_cell,
            border_cells=border_cells,
            thickness=thickness,
        )
        vis = pb.createVisualShape(
            pb.GEOM_MESH,
            fileName=str(obj),
            meshScale=[1.0, 1.0, 1.0],
            rgbaColor=[1, 1, 1, 1],
            physicsClientId=client,
        )
        pid = pb.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=vis,
            physicsClientId=client,
        )
        tex = pb.loadTexture(str(png), physicsClientId=client)
        pb.changeVisualShape(
            pid, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=client
        )
        att.plate_ids.append(pid)
        att.tag2parent.append(B @ tag.tag2body)
        att.tag_ids.append(tag.id)
    att.sync()
    return att


def attach_tag_body(client: int, body_id: int, tag_body: TagBody, **kwargs) -> TagAttachment:
    """:func:`attach_tags` for all tags of a :class:`~emp_perception.bodies.TagBody`."""
    return attach_tags(client, body_id, tag_body.tags, **kwargs)


def add_tagged_box(
    client: int,
    tag_body: TagBody,
    half_extents: Sequence[float],
    body2world: npt.ArrayLike,
    *,
    mass: float = 0.0,
    rgba: Sequence[float] = (0.75, 0.75, 0.75, 1.0),
    collision: bool = True,
    **kwargs,
) -> tuple[int, TagAttachment]:
    """A box body (frame at its centre) carrying the tags of ``tag_body``.

    Parameters
    ----------
    client : int
    tag_body : TagBody
        ``tag2body`` relative to the box centre.
    half_extents : (3,)
        [m].
    body2world : (4, 4)
        Initial pose.
    mass : float
        [kg]; 0 = static.
    rgba : (4,)
    collision : bool
        Give the box a collision shape (else visual only).
    kwargs
        Passed to :func:`attach_tags`.

    Returns
    -------
    (body id, TagAttachment)
    """
    import pybullet as pb

    T = np.asarray(body2world, dtype=float)
    if T.shape != (4, 4):
        raise InvalidInputError(f"body2world: expected shape (4, 4), got {T.shape}")
    he = [float(v) for v in half_extents]
    vis = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=he, rgbaColor=list(rgba), physicsClientId=client
    )
    col = (
        pb.createCollisionShape(pb.GEOM_BOX, halfExtents=he, physicsClientId=client)
        if collision
        else -1
    )
    bid = pb.createMultiBody(
        baseMass=float(mass),
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=T[:3, 3].tolist(),
        baseOrientation=quaternion_from_matrix(T[:3, :3]).tolist(),
        physicsClientId=client,
    )
    return bid, attach_tag_body(client, bid, tag_body, **kwargs)


def attach_config_tags(
    client: int,
    object_ids: Mapping[str, int],
    config: TagConfig,
    *,
    reference_half_extents: Sequence[float] | None = (0.05, 0.05, 0.05),
    reference_rgba: Sequence[float] = (0.6, 0.6, 0.6, 1.0),
    **kwargs,
) -> dict[str, TagAttachment]:
    """Tag plates for a simulator scene from a tag configuration.

    Every object of ``object_ids`` (scene name -> PyBullet body id; the body's base frame must
    be the object frame) whose name is a tag body of ``config`` gets that body's tags; the
    base reference body (if any) becomes a static box of ``reference_half_extents`` [m]
    centred on its frame at ``body2base`` (the world is the base frame), with its tags
    (``reference_half_extents=None``: plates only, no box).

    Returns
    -------
    dict name -> TagAttachment
        Call :meth:`TagAttachment.sync` on each (or pass them to :func:`render_camera`)
        before rendering, after objects moved.
    """
    out: dict[str, TagAttachment] = {}
    names = set(config.body_names)
    for name, bid in object_ids.items():
        if name in names and (config.base_reference is None or name != config.base_reference.body):
            out[name] = attach_tag_body(client, int(bid), config.body(name), **kwargs)
    ref = config.base_reference
    if ref is not None:
        body = config.body(ref.body)
        if reference_half_extents is None:
            out[ref.body] = attach_tag_body(client, -1, body, parent2world=ref.body2base, **kwargs)
        else:
            _, att = add_tagged_box(
                client, body, reference_half_extents, ref.body2base, rgba=reference_rgba, **kwargs
            )
            out[ref.body] = att
    return out


def degrade_image(
    rgb: npt.ArrayLike,
    *,
    blur_px: float = 0.0,
    blur_angle_deg: float = 0.0,
    gain: float = 1.0,
    noise_std: float = 0.0,
    rng: np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """Synthesised camera imperfections: linear motion blur, low light (gain), sensor noise.

    Parameters
    ----------
    rgb : (h, w, 3) or (h, w) uint8
    blur_px : float
        Length of a linear motion-blur kernel [px] (0: none).
    blur_angle_deg : float
        Its direction in the image [deg] (0: along u).
    gain : float
        Brightness factor (e.g. 0.15 for a dark scene), applied before the noise.
    noise_std : float
        Std of additive Gaussian noise [grey levels].
    rng : numpy Generator, optional
        For the noise (default: seeded 0).

    Returns
    -------
    uint8 image of the same shape (a new array).
    """
    import cv2

    img = np.asarray(rgb)
    if img.dtype != np.uint8:
        raise InvalidInputError(f"rgb: expected uint8, got {img.dtype}")
    out = img.astype(np.float32)
    if blur_px > 0:
        n = max(3, int(np.ceil(blur_px)) | 1)
        kernel = np.zeros((n, n), np.float32)
        c = (n - 1) / 2.0
        a = np.radians(blur_angle_deg)
        for s in np.linspace(-blur_px / 2.0, blur_px / 2.0, 4 * n):
            kernel[int(round(c + s * np.sin(a))), int(round(c + s * np.cos(a)))] += 1.0
        kernel /= kernel.sum()
        out = cv2.filter2D(out, -1, kernel, borderType=cv2.BORDER_REPLICATE)
    out *= float(gain)
    if noise_std > 0:
        g = rng if rng is not None else np.random.default_rng(0)
        out += g.normal(0.0, float(noise_std), size=out.shape).astype(np.float32)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------- camera


def projection_matrix_from_intrinsics(
    fx: float, fy: float, cx: float, cy: float, width: int, height: int, near: float, far: float
) -> NDArray[np.float64]:
    """(4, 4) OpenGL projection matrix (row-major) of an OpenCV pinhole camera.

    Maps OpenGL camera coordinates to clip space so that the normalised device coordinates
    ``x_ndc = 2 (u + 0.5) / width - 1`` and ``y_ndc = 1 - 2 (v + 0.5) / height``, with (u, v) the
    OpenCV pixel (centres at integers). Pass ``.T.flatten()`` (column-major) to PyBullet.
    """
    for name, val in (("fx", fx), ("fy", fy), ("near", near), ("far", far)):
        if not np.isfinite(val) or val <= 0:
            raise InvalidInputError(f"{name}: expected a positive finite number, got {val!r}")
    if not far > near:
        raise InvalidInputError(f"far ({far}) must exceed near ({near})")
    if width < 1 or height < 1:
        raise InvalidInputError(f"width/height: expected positive integers, got {width}x{height}")
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * fx / width
    P[0, 2] = 1.0 - 2.0 * (cx + 0.5) / width
    P[1, 1] = 2.0 * fy / height
    P[1, 2] = 2.0 * (cy + 0.5) / height - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P


def intrinsics_from_projection_matrix(
    projection: npt.ArrayLike, width: int, height: int
) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) [px, OpenCV convention] of an OpenGL projection matrix.

    ``projection`` is either (4, 4) row-major or PyBullet's 16 column-major floats.
    """
    M = np.asarray(projection, dtype=float)
    if M.shape == (16,):
        M = M.reshape(4, 4).T
    if M.shape != (4, 4):
        raise InvalidInputError(f"projection: expected (4, 4) or (16,), got {M.shape}")
    fx = 0.5 * M[0, 0] * width
    fy = 0.5 * M[1, 1] * height
    cx = 0.5 * (1.0 - M[0, 2]) * width - 0.5
    cy = 0.5 * (1.0 + M[1, 2]) * height - 0.5
    return float(fx), float(fy), float(cx), float(cy)


def view_matrix_from_camera_pose(camera2world: npt.ArrayLike) -> NDArray[np.float64]:
    """(4, 4) OpenGL view matrix (``world2gl``, row-major) from the optical frame's pose.

    ``camera2world`` is the (4, 4) transform of the OpenCV optical frame (z forward, x right,
    y down). Pass ``.T.flatten()`` (column-major) to PyBullet.
    """
    C = np.asarray(camera2world, dtype=float)
    if C.shape != (4, 4):
        raise InvalidInputError(f"camera2world: expected shape (4, 4), got {C.shape}")
    return GL2OPTICAL @ invert_transform(C)


def project_points_gl(
    points_world: npt.ArrayLike,
    view: npt.ArrayLike,
    projection: npt.ArrayLike,
    width: int,
    height: int,
) -> NDArray[np.float64]:
    """Pixels (n, 2) (OpenCV convention) of world points (n, 3) through OpenGL matrices.

    ``view`` and ``projection`` are (4, 4) row-major or PyBullet's 16 column-major floats.
    """
    V = np.asarray(view, dtype=float)
    P = np.asarray(projection, dtype=float)
    V = V.reshape(4, 4).T if V.shape == (16,) else V
    P = P.reshape(4, 4).T if P.shape == (16,) else P
    X = np.atleast_2d(np.asarray(points_world, dtype=float))
    Xh = np.hstack([X, np.ones((X.shape[0], 1))])
    clip = Xh @ (P @ V).T
    ndc = clip[:, :3] / clip[:, 3:4]
    u = 0.5 * (ndc[:, 0] + 1.0) * width - 0.5
    v = 0.5 * (1.0 - ndc[:, 1]) * height - 0.5
    return np.column_stack([u, v])


def render_camera(
    client: int,
    *,
    width: int,
    height: int,
    K: npt.ArrayLike,
    camera2world: npt.ArrayLike,
    near: float = 0.05,
    far: float = 4.0,
    attachments: Iterable[TagAttachment] = (),
    light_direction: Sequence[float] = (0.3, -0.4, 1.0),
    shadow: bool = False,
    ambient: float = 0.6,
    diffuse: float = 0.4,
    specular: float = 0.0,
    supersample: int = 1,
) -> NDArray[np.uint8]:
    """Render an RGB image (height, width, 3) uint8 with TinyRenderer.

    The image matches the OpenCV model ``K`` exactly (TinyRenderer's half-pixel shift,
    :data:`TINY_RENDERER_PIXEL_SHIFT`, is compensated).

    Parameters
    ----------
    client : int
        PyBullet physics client id.
    width, height : int
        Image size [px].
    K : (3, 3)
        OpenCV intrinsic matrix [px] (fx, fy, cx, cy used; no skew).
    camera2world : (4, 4)
        Optical frame (z forward, x right, y down) in the world frame.
    near, far : float
        Clipping planes [m].
    attachments : iterable of TagAttachment
        Synchronised to their parents before rendering.
    light_direction, shadow, ambient, diffuse, specular
        TinyRenderer lighting.
    supersample : int
        Render ``supersample`` times larger and average down (anti-aliasing, like a real
        lens/sensor; TinyRenderer itself neither anti-aliases nor filters textures). Costs
        ``supersample**2`` times the rendering time.
    """
    import pybullet as pb

    Km = np.asarray(K, dtype=float)
    if Km.shape != (3, 3):
        raise InvalidInputError(f"K: expected shape (3, 3), got {Km.shape}")
    ss = int(supersample)
    if ss < 1 or ss > 8:
        raise InvalidInputError(f"supersample: expected an integer in 1..8, got {supersample!r}")
    for att in attachments:
        att.sync()
    du, dv = TINY_RENDERER_PIXEL_SHIFT
    # Pixel u of the output covers render pixels ss u .. ss u + ss - 1: U = ss (u + 0.5) - 0.5.
    cx = ss * (Km[0, 2] + 0.5) - 0.5
    cy = ss * (Km[1, 2] + 0.5) - 0.5
    w, h = int(width) * ss, int(height) * ss
    P = projection_matrix_from_intrinsics(
        ss * Km[0, 0], ss * Km[1, 1], cx - du, cy - dv, w, h, near, far
    )
    V = view_matrix_from_camera_pose(camera2world)
    out = pb.getCameraImage(
        w,
        h,
        viewMatrix=V.T.flatten().tolist(),
        projectionMatrix=P.T.flatten().tolist(),
        renderer=pb.ER_TINY_RENDERER,
        lightDirection=list(light_direction),
        shadow=int(bool(shadow)),
        lightAmbientCoeff=float(ambient),
        lightDiffuseCoeff=float(diffuse),
        lightSpecularCoeff=float(specular),
        flags=pb.ER_NO_SEGMENTATION_MASK,
        physicsClientId=client,
    )
    rgb = np.asarray(out[2], dtype=np.uint8).reshape(h, w, 4)[:, :, :3]
    if ss > 1:
        import cv2

        rgb = cv2.resize(rgb, (int(width), int(height)), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(rgb)
