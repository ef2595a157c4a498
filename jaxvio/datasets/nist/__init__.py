"""The NIST StRD nonlinear-regression suite: 27 certified least-squares problems.

The Statistical Reference Datasets (StRD) of NIST's Information Technology
Laboratory give, for each problem, a model ``y = f(b, x) + e``, observations,
two starting points ("Start 1", far from the solution, and "Start 2", closer)
and *certified* parameter values computed in high precision.  They are the
standard test of a nonlinear least-squares solver's accuracy.

The 27 ``.dat`` files ship inside jaxvio (package data ``jaxvio/data/nist``) and
are read with :mod:`importlib.resources`; see ``jaxvio/data/nist/README.md`` for
their provenance and checksums.

The package: :mod:`~jaxvio.datasets.nist.models` (the 27 model functions),
:mod:`~jaxvio.datasets.nist.problems` (the reader, :class:`NistProblem` with the
certified values, residuals) and :mod:`~jaxvio.datasets.nist.accuracy` (the log
relative error, LRE).

Usage::

    from jaxvio.datasets import nist

    p = nist.load("Misra1a")
    f = nist.residual(p)             # f(b) = model(b, x) - y, shape (n_obs,)
    b = my_solver(f, p.start1)
    digits = nist.lre(b, p.certified)  # correct significant digits

Conventions:

* ``residual`` is ``f(b) = model(b, x) - y``; NIST's residual sum of squares is
  ``RSS = sum_i f_i(b)^2`` (no factor 1/2).
* Nelson's model is written for ``log y``: ``log[y] = b1 - b2*x1*exp[-b3*x2]``.
  For that problem :attr:`NistProblem.y` is ``log`` of the data column (the
  column as printed is kept in :attr:`NistProblem.y_data`), so the residual is
  ``model(b, x) - log(y_data)`` and its RSS is the certified one.
* Roszman1's ``arctan[b3/(x-b4)]`` is the two-argument branch
  ``atan2(b3, x - b4)``: every observation has ``x - b4 < 0``, and only that
  branch reproduces the certified RSS (the one-argument ``arctan`` differs by
  ``pi``, i.e. shifts ``b1`` by 1).
"""


from .accuracy import LRE_MAX_DIGITS, lre, lre_per_parameter, noise_floor_lre
from .models import model, names
from .problems import NistProblem, load, residual, residual_with_args, rss

__all__ = ["NistProblem", "names", "load", "model", "residual", "residual_with_args", "rss", "lre", "lre_per_parameter",
           "noise_floor_lre", "LRE_MAX_DIGITS"]
