"""The keyframe decision for a full window (VINS-Mono's parallax test)."""

from __future__ import annotations

import numpy as np

from .landmarks import Landmarks

MIN_COMMON = 20  # fewer landmarks seen in both frames than this: a keyframe (tracking is thin)


def is_keyframe(lms: Landmarks, a: int, b: int, parallax: float | None) -> bool:
    """Whether frame slot ``b`` is a keyframe after slot ``a``: the landmarks seen in both
    moved on average by at least ``parallax`` on the normalized plane,

        mean_l |uv_l,a − uv_l,b| ≥ parallax,

    or fewer than ``MIN_COMMON`` landmarks are seen in both.  ``parallax=None``: every
    frame is a keyframe.  A full window marginalizes its oldest frame when the
    second-newest is a keyframe, and drops the second-newest otherwise."""
    if parallax is None:
        return True
    both = lms.seen[:, a] & lms.seen[:, b] & lms.live
    if both.sum() < MIN_COMMON:
        return True
    return bool(np.linalg.norm(lms.uv[both, a] - lms.uv[both, b], axis=1).mean() >= parallax)
