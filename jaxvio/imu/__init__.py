"""IMU preintegration: midpoint steps, their Jacobians, covariance and bias correction.

Conventions (``docs/DESIGN.md``, seed lecture eqs. 25-47 and 77-78):

* measurements ``ω̃ = ω_b + b_g + n_g`` and ``ã = q_bw (a_w + g_w) + b_a + n_a`` with
  ``g_w = [0, 0, 9.81]`` (world z up), so an IMU at rest reads ``ã ≈ +9.81 ẑ_b``;
* the delta state is ``(α, q, β, b_a, b_g)``: position-like, rotation ``q_{b_i b_k}``
  (Hamilton ``[w, x, y, z]``), velocity-like, and the biases used to integrate;
* its 15-dim error state is ``[δα, δθ, δβ, δb_a, δb_g]`` with the rotation perturbed on
  the right, ``q ⊞ δθ = q ⊗ Exp(δθ)`` (see :func:`state_plus` / :func:`state_minus`);
* the 18-dim step noise is ``[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`` (seed eq. 44).

Modules (each names the seed equations it implements):

* :mod:`~jaxvio.imu.noise` — :class:`ImuNoise`, its two modes and the double use of samples
  (seed eq. 44), :data:`MONTE_CARLO_NOTE`;
* :mod:`~jaxvio.imu.midpoint` — :class:`DeltaState`, :func:`state_plus` / :func:`state_minus`,
  :func:`midpoint_step` (seed eq. 34) and the dense step Jacobians F, G (seed eqs. 45-47);
  :data:`G_W`;
* :mod:`~jaxvio.imu.soa` — structure-of-arrays 3-vectors, 3×3 matrices and rotations;
* :mod:`~jaxvio.imu.propagation` — the block-structured recursion of the deltas, ``J``
  (seed eq. 78) and ``Σ`` (seed eq. 44) that every preintegration path runs;
* :mod:`~jaxvio.imu.preintegration` — :func:`preintegrate` of one segment, its result
  :class:`Preintegrated` (and :class:`ImuSamples`), the padding to few compiled lengths and
  the pieces of segments longer than :data:`MAX_PIECE`;
* :mod:`~jaxvio.imu.batch` — :func:`preintegrate_batch` (many segments at once),
  :func:`preintegrate_masked` (a buffer inside ``jit``), :func:`compilation_counts`;
* :mod:`~jaxvio.imu.correction` — :func:`correct` (seed eqs. 77-78), :func:`repropagate`,
  :func:`update_bias`, :func:`predict` (seed eq. 32) and :func:`integrate`;
* :mod:`~jaxvio.imu.validation` — the input checks and :class:`ImuGapWarning`.

The IMU factor built on these deltas (its residual, analytic Jacobians and whitening)
is :mod:`jaxvio.factors.imu`: it imports this package, never the reverse.
"""

from .batch import compilation_counts, preintegrate_batch, preintegrate_masked
from .correction import correct, integrate, predict, repropagate, update_bias
from .midpoint import G_W, DeltaState, midpoint_step, state_minus, state_plus
from .noise import MONTE_CARLO_NOTE, ImuNoise
# (MAX_PIECE here is a copy: the code reads, and a test patches, preintegration.MAX_PIECE)
from .preintegration import MAX_PIECE, ImuSamples, Preintegrated, preintegrate
from .validation import ImuGapWarning

__all__ = [
    "G_W", "ImuNoise", "ImuGapWarning", "DeltaState", "ImuSamples", "Preintegrated", "state_plus", "state_minus",
    "midpoint_step", "preintegrate", "preintegrate_batch", "preintegrate_masked", "integrate", "correct", "repropagate",
    "update_bias", "predict", "compilation_counts", "MONTE_CARLO_NOTE", "MAX_PIECE",
]
