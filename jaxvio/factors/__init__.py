"""One file per factor type: each gives a residual in JAX and its analytic Jacobian."""
