"""The optimizer (SPEC section 6): make every set congruent while the shell stays on
its design surface and neighbours' side faces stay flush.

Layout, each module one job:

* :mod:`~fabshell.optim.options`: the targets (``InternalTolerances``), the
  run's settings (``OptimizeOptions``) and its result (``OptimizeResult``);
* :mod:`~fabshell.optim.terms`: the quantities constrained (edge lengths and
  diagonals, planarity, areas, fold angles, surface distances) and their
  local gradients;
* :mod:`~fabshell.optim.problem`: ``CongruenceProblem``, the variables
  ``z = [y, beta, L*]``, the active subsets and the measures (``worst``);
  seen by least squares through :mod:`~fabshell.optim.rows` and by nlopt
  through :mod:`~fabshell.optim.smooth`;
* :mod:`~fabshell.optim.lsq`: the sparse Levenberg-Marquardt;
* :mod:`~fabshell.optim.nlopt_phase`: nlopt after the least squares;
* :mod:`~fabshell.optim.solve`: ``optimize``, the two phases in order;
* :mod:`~fabshell.optim.bevels`: the bevels of the molds (a minimax LP);
* :mod:`~fabshell.optim.bearing`: bevels turned where the joints bear short
  (nlopt's SLSQP, the facing tolerance a constraint).
"""

from .bevels import minimax_bevels
from .options import InternalTolerances, OptimizeOptions, OptimizeResult, optimization_free_mask
from .problem import CongruenceProblem
from .solve import excess, optimize

__all__ = [
    "CongruenceProblem",
    "InternalTolerances",
    "OptimizeOptions",
    "OptimizeResult",
    "excess",
    "minimax_bevels",
    "optimization_free_mask",
    "optimize",
]
