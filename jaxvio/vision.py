"""The visual factor: inverse-depth reprojection error (see :mod:`jaxvio.factors.vision`)."""

from .factors.vision import LAMBDA_MIN, Z_MIN, jacobians, point_in_target, residual, residual_and_valid

__all__ = ["residual", "jacobians", "residual_and_valid", "point_in_target", "Z_MIN", "LAMBDA_MIN"]
