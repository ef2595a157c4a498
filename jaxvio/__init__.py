"""jaxvio: the back end of optimization-based visual-inertial odometry, in JAX.

Importing ``jaxvio`` switches JAX to 64-bit floats (``jax_enable_x64``): every
estimate in jaxvio is computed in float64.  To enable it yourself before any other
JAX code runs, set the environment variable ``JAX_ENABLE_X64=1`` or call
``jax.config.update("jax_enable_x64", True)``.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import lie, solver  # noqa: E402

__version__ = "0.1.0"

__all__ = ["lie", "solver", "__version__"]
