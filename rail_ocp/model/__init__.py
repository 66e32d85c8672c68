"""Stage 2, the model: route geometry, the symbolic train ODE, its compiled code, steady states.

* :mod:`~rail_ocp.model.geometry`: gradient, curvature and plan position along the route.
* :mod:`~rail_ocp.model.train_model`: the train ODE, built once in CasADi.
* :mod:`~rail_ocp.model.compiled`: the ODE as C code, built once per line and train.
* :mod:`~rail_ocp.model.steady`: closed-form steady states of the paper's equations.
* :mod:`~rail_ocp.model.solution`: a trajectory of the model, whoever computed it.
"""

from rail_ocp.model.solution import SectionSteady, Solution
from rail_ocp.model.train_model import ModelOptions, TrainModel

__all__ = ["ModelOptions", "SectionSteady", "Solution", "TrainModel"]
