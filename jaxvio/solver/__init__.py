"""The nonlinear least-squares solvers of jaxvio (one implementation for every problem).

* :func:`least_squares` — the user entry point (``scipy.optimize.least_squares`` style).
* :mod:`.lm` (Levenberg-Marquardt), :mod:`.dogleg`, :mod:`.linesearch` (steepest
  descent, Gauss-Newton, Newton) — the jitted loops.
* :mod:`.damping` — LM damping strategies; :mod:`.linear` — normal-equation systems;
  :mod:`.problem` — residual blocks → linear system; :mod:`.result` — status and trace.
"""

from .api import METHODS, least_squares, run
from .common import Tolerances
from .damping import STRATEGIES
from .result import Result, Status, Trace

__all__ = ["least_squares", "run", "METHODS", "STRATEGIES", "Result", "Status", "Trace", "Tolerances"]
