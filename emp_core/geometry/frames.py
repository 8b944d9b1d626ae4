"""Which frame a measured pose is in, and how to bring it into the base frame (pure logic).

Every pose a node receives names its frame (``header.frame_id``). A pose in the wrong frame
used as if it were in the base frame moves the robot to the wrong place with nothing to
show for it, so a :class:`FrameResolver` decides per message:

* ``frame_id`` equal to the base frame: used as is;
* ``frame_id`` with a configured static transform (``frame2base``, e.g. camera extrinsics):
  the pose is transformed, ``pose_in_base = frame2base * pose_in_frame``;
* anything else -- an unknown frame, and the empty string unless ``accept_empty`` -- is
  refused with a reason naming the frame and the frames that would have been accepted.

Static transforms are read from a mapping ``{frame: [x, y, z, qx, qy, qz, qw]}`` (the pose of
``frame`` in the base frame [m], quaternion x, y, z, w), e.g. the YAML string of a node
parameter: ``"{camera_color_optical_frame: [0.5, 0.0, 0.8, 0.0, 0.7071068, 0.0, 0.7071068]}"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

from emp_core.exceptions import InvalidInputError

from .poses import compose_poses
from .rotations import check_pose

__all__ = ["FrameResolver", "parse_frame_transforms"]


def parse_frame_transforms(spec: object, base_frame: str) -> dict[str, NDArray[np.float64]]:
    """``{frame: frame2base pose (7,)}`` from a mapping or its YAML/JSON text ("" -> {}).

    Raises :class:`InvalidInputError` naming the entry on a malformed pose, an empty frame
    name, or a transform for the base frame itself.
    """
    if isinstance(spec, str):
        if not spec.strip():
            return {}
        import yaml

        try:
            spec = yaml.safe_load(spec)
        except yaml.YAMLError as exc:
            raise InvalidInputError(f"frame transforms: not YAML/JSON: {exc}") from exc
    if spec is None:
        return {}
    if not isinstance(spec, Mapping):
        raise InvalidInputError(
            "frame transforms: expected a mapping {frame: [x, y, z, qx, qy, qz, qw]}, "
            f"got {type(spec).__name__}"
        )
    out: dict[str, NDArray[np.float64]] = {}
    for frame, pose in spec.items():
        name = str(frame).strip()
        if not name:
            raise InvalidInputError("frame transforms: an entry has an empty frame name")
        if name == base_frame:
            raise InvalidInputError(
                f"frame transforms: {name!r} is the base frame (its transform is the identity)"
            )
        try:
            arr = check_pose(pose, name=f"transform of {name!r}")
        except (InvalidInputError, ValueError, TypeError) as exc:
            raise InvalidInputError(f"frame transforms: {name!r}: {exc}") from exc
        arr.setflags(write=False)
        out[name] = arr
    return out


@dataclass
class FrameResolver:
    """Bring poses stamped in a named frame into ``base_frame``; see the module docstring.

    Parameters
    ----------
    base_frame : str
        The frame every accepted pose is returned in (e.g. ``fr3_link0``).
    transforms : mapping, optional
        ``{frame: frame2base pose (7,)}`` static transforms (see :func:`parse_frame_transforms`).
    accept_empty : bool
        Treat an empty ``frame_id`` as the base frame (default False: refused).
    """

    base_frame: str
    transforms: Mapping[str, npt.ArrayLike] = field(default_factory=dict)
    accept_empty: bool = False

    def __post_init__(self) -> None:
        if not self.base_frame:
            raise InvalidInputError("FrameResolver: base_frame must be a non-empty frame name")
        self.transforms = parse_frame_transforms(dict(self.transforms), self.base_frame)

    @property
    def accepted_frames(self) -> tuple[str, ...]:
        """Frame names this resolver accepts (the base frame first)."""
        return (self.base_frame, *sorted(self.transforms))

    def refusal(self, frame_id: str) -> str:
        """Why a pose in ``frame_id`` is refused ("" if it is accepted)."""
        if frame_id == self.base_frame or frame_id in self.transforms:
            return ""
        if frame_id == "" and self.accept_empty:
            return ""
        shown = repr(frame_id) if frame_id else "'' (empty frame_id)"
        return (
            f"frame: pose in {shown}, expected one of {list(self.accepted_frames)} "
            "(configure a static transform for that frame to accept it)"
        )

    def to_base(self, pose: NDArray[np.float64], frame_id: str) -> NDArray[np.float64]:
        """``pose`` (7,) given in ``frame_id`` expressed in the base frame (a new array).

        The caller checks :meth:`refusal` first; an unknown frame raises
        :class:`InvalidInputError`. The input is not checked for finiteness (the pose gate
        does that) and never modified.
        """
        if frame_id == self.base_frame or (frame_id == "" and self.accept_empty):
            return np.array(pose, dtype=float)
        frame2base = self.transforms.get(frame_id)
        if frame2base is None:
            raise InvalidInputError(self.refusal(frame_id))
        p = np.asarray(pose, dtype=float)
        n = float(np.linalg.norm(p[3:]))
        if not n > 0:  # let the gate reject it; do not divide by zero here
            return p.copy()
        q = p.copy()
        q[3:] /= n
        return compose_poses(frame2base, q)
