"""What MARGIN_OLD does with the landmarks of the frame it removes (``WindowConfig.landmark_handoff``).

Every triangulated landmark hosted in slot 0 goes into the prior with all its
observations in the window.  ``"rehost"`` (VINS-Mono, the default) hands it to the next
frame that sees it, so those observations are factors of the next windows again;
``"restart"`` frees it, and a track that goes on starts again from its next
observation.  An observation is identified here by its frame's time and its ``uv``;
the test collects, over a run, the observations each MARGIN_OLD put into the prior and
the observations every later window solve used (its visual factors and the hosts'
bearings), and counts those used after they were marginalized.
"""

import dataclasses

import numpy as np
import pytest

from jaxvio import sim
from jaxvio.vio.estimator import SlidingWindowEstimator, WindowConfig

CFG = WindowConfig(window_size=6, max_landmarks=60, max_iterations=8)


def _observations(data, times, hosted_in=None):
    """``{(t, u, v)}``: the visual entries the window solve uses (set, active landmark, live
    frames, not the host) and their hosts' bearings; with ``hosted_in``, only those of
    landmarks hosted in that slot."""
    lm, f = np.asarray(data.obs_landmark), np.asarray(data.obs_frame)
    host, fm = np.asarray(data.host), np.asarray(data.frame_mask)
    use = np.asarray(data.obs_mask) & np.asarray(data.lm_mask)[lm] & (f != host[lm]) & fm[f] & fm[host[lm]]
    if hosted_in is not None:
        use &= host[lm] == hosted_in
    uv, uvh = np.asarray(data.obs_uv), np.asarray(data.uv_host)
    out = {(times[f[k]], *uv[k]) for k in np.flatnonzero(use)}
    return out | {(times[host[s]], *uvh[s]) for s in np.unique(lm[use])}


def _reuse(handoff: str):
    """``(marginalized, reused, MARGIN_OLD slides)`` over 1.5 s of the standard sequence."""
    seq = sim.simulate(duration=1.5, n_random_landmarks=20, seed=3)
    est = SlidingWindowEstimator(seq.imu_noise_model(), seq.T_bc, dataclasses.replace(CFG, landmark_handoff=handoff),
                                 gravity=seq.gravity, keep_inputs=True)
    gt = np.asarray(seq.body_poses)
    est.initialize(seq.t_cam[0], gt[0], seq.speed_bias(0))
    marginalized, reused, slides = set(), set(), 0
    for j in range(1, len(seq.t_cam)):
        times = est.times.copy()
        times[est.n] = seq.t_cam[j]  # the frame's slot during its solve and slide
        est.add_frame(seq.t_cam[j], seq.imu_segment(seq.t_cam[j - 1], seq.t_cam[j]), *seq.frame(j))
        reused |= _observations(est.last_solve_input[1], times) & marginalized
        if est.diagnostics.slides[-1] == "M":
            marginalized |= _observations(est.last_slide_input[1], times, hosted_in=0)
            slides += 1
    return marginalized, reused, slides


@pytest.mark.parametrize("handoff", ["rehost", "restart"])
def test_observations_in_the_prior_are_used_again_only_when_rehosted(handoff):
    marginalized, reused, slides = _reuse(handoff)
    print(f"\n{handoff}: {slides} MARGIN_OLD slides put {len(marginalized)} observations into the prior; "
          f"{len(reused)} of them were factors of a later window")
    assert slides >= 5 and len(marginalized) > 100
    if handoff == "rehost":
        assert len(reused) > 0.3 * len(marginalized)  # VINS-Mono: counted twice
    else:
        assert not reused  # each observation used once


def test_landmark_handoff_is_validated():
    from jaxvio.vio.estimator.config import check_config

    with pytest.raises(ValueError, match="landmark_handoff"):
        check_config(dataclasses.replace(CFG, landmark_handoff="keep"))
