"""System identification and gradients: the slider model fitted to a lab's logs.

Promises (``docs/fit.md``):

* :mod:`~formation.fit.parameters`: the registry of differentiable, fittable
  physical parameters (mass, inertia, centre-of-mass offset, thrust scale and
  misalignment per thruster, bearing flow, exhaust velocity).
* :mod:`~formation.fit.log`: the CSV / Parquet flight-log layout, read and written.
* :mod:`~formation.fit.model`: short-horizon prediction of a log by the slider model.
* :mod:`~formation.fit.solve`: Levenberg-Marquardt least squares with
  Gauss-Newton uncertainties.
* :mod:`~formation.fit.report`: table, residual figure, scenario file.
* :mod:`~formation.fit.synthetic`: logs flown by the simulator.
"""

from formation.fit.log import FlightLog, LogError, read_log, write_log
from formation.fit.parameters import PARAMETERS, Parameter, get, set_, set_many
from formation.fit.solve import FitResult, Prior, fit

__all__ = [
    "PARAMETERS",
    "FitResult",
    "FlightLog",
    "LogError",
    "Parameter",
    "Prior",
    "fit",
    "get",
    "read_log",
    "set_",
    "set_many",
    "write_log",
]
