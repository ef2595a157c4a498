"""What an estimator run records: one entry per window solve and per frame, and the
counts of what its gates and slides did."""

from __future__ import annotations

import dataclasses

import numpy as np

from ...solver import Status
from . import health as _health

MARGINALIZE_OLDEST = "M"  # a full window marginalized its oldest frame (the second-newest was a keyframe)
DROP_SECOND_NEWEST = "D"  # a full window dropped its second-newest frame (MARGIN_SECOND_NEW)


@dataclasses.dataclass
class Diagnostics:
    """Per window solve (one per :meth:`SlidingWindowEstimator.add_frame`): ``status``
    (:class:`jaxvio.solver.Status` values), ``iterations``, ``costs`` ``(initial, final)``,
    ``solve_times`` [s] (of the whole compiled step, the solve and the frame's bookkeeping
    with it; the first includes compilation), ``active_landmarks`` after the
    solve and its gates, ``slides`` (``"M"``, ``"D"``, or ``""`` while the window is not
    full).  Counts: ``failed`` solves (result discarded, previous state kept),
    ``landmarks_removed`` and ``observations_rejected`` by the gates, ``dropped`` frames
    (MARGIN_SECOND_NEW), ``observations_truncated`` (beyond the capacity K)."""

    status: list = dataclasses.field(default_factory=list)
    iterations: list = dataclasses.field(default_factory=list)
    costs: list = dataclasses.field(default_factory=list)
    solve_times: list = dataclasses.field(default_factory=list)
    active_landmarks: list = dataclasses.field(default_factory=list)
    slides: list = dataclasses.field(default_factory=list)
    health: list = dataclasses.field(default_factory=list)
    health_t: list = dataclasses.field(default_factory=list)
    health_values: list = dataclasses.field(default_factory=list)
    health_t0: float = float("nan")
    failed: int = 0
    landmarks_removed: int = 0
    observations_rejected: int = 0
    dropped: int = 0
    observations_truncated: int = 0

    def record_step(self, out: dict, counters: dict, seconds: float) -> None:
        """One frame's outputs of :func:`jaxvio.vio.estimator.step.step` (host arrays), the
        state's ``counters`` after it, and the wall time of the step."""
        self.status.append(int(out["status"]))
        self.iterations.append(int(out["iterations"]))
        self.costs.append((float(out["initial_cost"]), float(out["cost"])))
        self.solve_times.append(seconds)
        self.active_landmarks.append(int(out["active_landmarks"]))
        self.slides.append({1: MARGINALIZE_OLDEST, 0: DROP_SECOND_NEWEST}.get(int(out["keyframe"]), ""))
        self.health.append(int(out["health"]))
        self.health_t.append(float(out["t"]))
        self.health_values.append({k: v.item() for k, v in out["health_values"].items()})
        for k, v in counters.items():
            setattr(self, k, int(v))

    def health_summary(self) -> dict:
        """The run's health (:func:`jaxvio.vio.estimator.health.summarize`)."""
        return _health.summarize(self.health, self.health_t, self.health_t0)

    def per_frame(self) -> dict[str, np.ndarray]:
        """The per-solve records as arrays, one row per frame after the first: ``status``,
        ``iterations``, ``initial_cost``, ``cost``, ``solve_time``, ``active_landmarks``,
        ``keyframe`` (1: the oldest was marginalized, 0: the second-newest dropped,
        −1: the window was not full), ``health`` (the health bits of the solve)."""
        costs = np.asarray(self.costs, np.float64).reshape(-1, 2)
        slide = np.asarray(self.slides, dtype=object)
        return dict(status=np.asarray(self.status, np.int64), iterations=np.asarray(self.iterations, np.int64),
                    initial_cost=costs[:, 0], cost=costs[:, 1], solve_time=np.asarray(self.solve_times),
                    active_landmarks=np.asarray(self.active_landmarks, np.int64),
                    keyframe=np.where(slide == MARGINALIZE_OLDEST, 1, np.where(slide == DROP_SECOND_NEWEST, 0, -1)),
                    health=np.asarray(self.health, np.int64))

    def summary(self) -> dict:
        """``solves`` (total), ``failed`` (results discarded, previous state kept),
        ``converged`` (a ``CONVERGED_*`` status), one count per
        :class:`jaxvio.solver.Status` name that occurred, and ``health``
        (:meth:`health_summary`: ``ok``, the checks that fired, when first)."""
        st = np.asarray(self.status, dtype=np.int64)
        out = dict(solves=int(st.size), failed=int(self.failed),
                   converged=int(sum(Status(int(v)).converged for v in st)))
        for v, c in zip(*np.unique(st, return_counts=True)):
            out[Status(int(v)).name] = int(c)
        out["health"] = self.health_summary()
        return out
