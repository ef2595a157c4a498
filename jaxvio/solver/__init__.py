"""The nonlinear least-squares solvers of jaxvio (one implementation for every problem).

* :func:`least_squares` — the user entry point (``scipy.optimize.least_squares`` style).
* :mod:`.loop` — the one solver loop (typed state, accept / relinearize, stopping
  tests, trace) and the descents it runs: :mod:`.lm` (Levenberg-Marquardt),
  :mod:`.dogleg`, :mod:`.linesearch` (steepest descent, Gauss-Newton, Newton).
* :mod:`.damping` — LM damping strategies as data (:class:`~.damping.Strategy`); :mod:`.linear` — normal-equation systems;
  :mod:`.problem` — residual blocks → linear system; :mod:`.result` — status and trace.
* :mod:`.factor_group` — factor types and groups declared as data (:class:`Factor`,
  :class:`FactorGroup`, :class:`Var`); :mod:`.assembly` — the one engine that turns
  groups into Schur-structured or dense normal equations; :mod:`.schur` — the Schur solve.
"""

from .api import METHODS, least_squares, run
from .common import Tolerances
from .factor_group import Factor, FactorGroup, Var
from .damping import STRATEGIES
from .result import Result, Status, Trace

__all__ = ["least_squares", "run", "METHODS", "STRATEGIES", "Result", "Status", "Trace", "Tolerances", "Factor",
           "FactorGroup", "Var"]
