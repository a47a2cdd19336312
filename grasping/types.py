"""Plain data types shared by the grasp generators.

Pose notation is monogram: ``X_AB`` is the pose of frame B measured and expressed in frame A, as a 4x4
homogeneous matrix in metres. A :class:`GraspSet` holds gripper poses ``X_FG`` in one named frame F.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GraspSet:
    """N parallel-jaw grasps expressed in the frame named ``frame``.

    Attributes:
        X: (N, 4, 4) gripper poses X_FG; G is the gripper base frame (Drake ``panda_hand``: z = approach,
            y = closing direction).
        widths: (N,) distance between the two finger contacts, metres.
        scores: (N,) confidence, higher is better (Contact-GraspNet: probability in [0, 1]).
        contacts: (N, 3) contact point of each grasp in F, metres.
        segment_ids: (N,) int segment of the contact point, -1 = none.
        frame: name of F, e.g. "C" (camera) or "W" (world).
    """

    X: np.ndarray
    widths: np.ndarray
    scores: np.ndarray
    contacts: np.ndarray
    segment_ids: np.ndarray
    frame: str

    def __post_init__(self) -> None:
        X = np.asarray(self.X, dtype=np.float64)
        if X.ndim != 3 or X.shape[1:] != (4, 4):
            raise ValueError(f"GraspSet.X must have shape (N, 4, 4), got {X.shape}")
        n = X.shape[0]
        contacts = np.asarray(self.contacts, dtype=np.float64)
        if contacts.size == 0:
            contacts = contacts.reshape(0, 3)
        arrays = {
            "widths": (np.asarray(self.widths, dtype=np.float64), (n,)),
            "scores": (np.asarray(self.scores, dtype=np.float64), (n,)),
            "contacts": (contacts, (n, 3)),
        }
        for name, (value, shape) in arrays.items():
            if value.shape != shape:
                raise ValueError(f"GraspSet.{name} must have shape {shape} for N={n} grasps, got {value.shape}")
        segment_ids = np.asarray(self.segment_ids)
        if segment_ids.shape != (n,):
            raise ValueError(f"GraspSet.segment_ids must have shape ({n},), got {segment_ids.shape}")
        if n and not np.issubdtype(segment_ids.dtype, np.integer):
            raise ValueError(f"GraspSet.segment_ids must be integers, got dtype {segment_ids.dtype}")
        if not isinstance(self.frame, str) or not self.frame:
            raise ValueError(f"GraspSet.frame must be a non-empty frame name, got {self.frame!r}")
        object.__setattr__(self, "X", X)
        for name, (value, _) in arrays.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "segment_ids", segment_ids.astype(np.int64))

    def __len__(self) -> int:
        return self.X.shape[0]

    @classmethod
    def empty(cls, frame: str) -> GraspSet:
        """A set with no grasps in ``frame``."""
        return cls(np.zeros((0, 4, 4)), np.zeros(0), np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int64), frame)

    @classmethod
    def concatenate(cls, sets: list[GraspSet]) -> GraspSet:
        """One set of all grasps of ``sets`` (at least one, all in the same frame), in that order."""
        if not sets:
            raise ValueError("concatenate needs at least one GraspSet")
        frames = {g.frame for g in sets}
        if len(frames) != 1:
            raise ValueError(f"cannot concatenate grasp sets in different frames: {sorted(frames)}")
        return cls(*(np.concatenate([getattr(g, k) for g in sets]) for k in
                     ("X", "widths", "scores", "contacts", "segment_ids")), sets[0].frame)

    def transformed(self, X_AF: np.ndarray, new_frame: str) -> GraspSet:
        """Re-express the set in frame A, given X_AF (the pose of this set's frame F in A)."""
        X_AF = np.asarray(X_AF, dtype=np.float64)
        if X_AF.shape != (4, 4):
            raise ValueError(f"X_AF must be a 4x4 homogeneous transform, got shape {X_AF.shape}")
        contacts_A = self.contacts @ X_AF[:3, :3].T + X_AF[:3, 3]
        return GraspSet(X_AF @ self.X, self.widths.copy(), self.scores.copy(), contacts_A,
                        self.segment_ids.copy(), new_frame)

    def select(self, mask_or_idx: np.ndarray) -> GraspSet:
        """The subset given by a boolean mask of length N or an array of integer indices (in that order)."""
        sel = np.asarray(mask_or_idx)
        if sel.dtype == bool and sel.shape != (len(self),):
            raise ValueError(f"boolean mask must have shape ({len(self)},), got {sel.shape}")
        if sel.dtype != bool:
            if sel.size and not np.issubdtype(sel.dtype, np.integer):
                raise ValueError(f"select() takes a boolean mask or integer indices, got dtype {sel.dtype}")
            sel = sel.astype(np.int64).reshape(-1)
        return GraspSet(self.X[sel], self.widths[sel], self.scores[sel], self.contacts[sel],
                        self.segment_ids[sel], self.frame)

    def sorted_by_score(self) -> GraspSet:
        """The same grasps, highest score first (stable for ties)."""
        return self.select(np.argsort(-self.scores, kind="stable"))
