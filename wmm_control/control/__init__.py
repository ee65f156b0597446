"""Control laws: PPF (17)-(25), MLNN (15)-(16), (34)-(43), ARC (33), (36), the proposed law (52) and (71).

:class:`Controller` is the contract both laws keep (:data:`CONTROLLERS`), written as a :class:`typing.Protocol`
and checked in test/test_contracts.py by name, signature and one real step.
"""

from __future__ import annotations

from typing import Callable, Protocol, runtime_checkable

import numpy as np

from wmm_control.control.gains import PIDGains, spr_reason
from wmm_control.control.neural_ppf import AdaptiveState, Diagnostics, NeuralPPFController
from wmm_control.control.passivity_arc import PassivityARCController, PassivityARCState
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError
from wmm_control.model.robot import RobotModel

__all__ = ["PPF", "PIDGains", "spr_reason", "NeuralPPFController", "PassivityARCController", "AdaptiveState",
           "PassivityARCState", "Diagnostics", "Controller", "ControllerState", "make_controller", "CONTROLLERS"]


@runtime_checkable
class ControllerState(Protocol):
    """A law's adaptive state: what it integrates, explicit so that it can be saved, reset and compared."""

    def copy(self) -> ControllerState:
        """A deep copy (a snapshot: the law may advance the live state's arrays in place)."""


@runtime_checkable
class Controller(Protocol):
    """A control law for one robot, ticked once per control period by its host (runner, node, bench).

    Vectors are in the robot file's order: outputs y (p,), actuators τ_a (p,); q (nq,) and v (p,) in the
    controller's coordinates (:class:`wmm_sim.plants.Plant`).
    """

    name: str  #: the value of the ``controller`` parameter that builds it
    p: int  #: number of outputs = number of actuators
    dt: float  #: [s] the control period 1 / rate_hz, the Euler step of the adaptive laws
    tau_max: float  #: [N·m] the law's own saturation: ``limits.torque``, at most the robot's lowest rating
    ppf: PPF  #: the scenario's envelope (17)-(18): the law's own (52), or the figures' and metrics' (71)
    state: ControllerState  #: the adaptive state, advanced by ``step``, set back by ``reset``

    @property
    def n_alpha(self) -> int:
        """Entries of the adaptive robust parameter vector that :attr:`Diagnostics.alpha` carries
        (α̂ of (36) for (52), θ̂ for (71)): the width of the ``alpha`` series and internals."""

    def configure(self, params: dict) -> None:
        """Validate and apply a full flat parameter set (the controller node's), all or nothing; raises
        :class:`~wmm_control.errors.ConfigError` and leaves the law untouched on a bad one."""

    def reset(self) -> None:
        """The adaptive state to its initial value."""

    def step(self, t: float, q: np.ndarray, v: np.ndarray, y_d: np.ndarray, yd_dot: np.ndarray,
             yd_ddot: np.ndarray) -> tuple[np.ndarray, Diagnostics]:
        """One control period at t [s] from the state (q, v) and the reference sample (y_d, ẏ_d, ÿ_d) (p,)
        each: τ_a (p,) [N·m], saturated and always finite, and the step's :class:`Diagnostics`; advances the
        adaptive state (not on a failed step: ``diag.ok`` False, zero effort)."""


#: ``controller`` parameter → the law's class, built as ``cls(params, nominal)``.
CONTROLLERS: dict[str, Callable[[dict, RobotModel], Controller]] = {"neural_ppf": NeuralPPFController,
                                                                    "passivity_arc": PassivityARCController}


def make_controller(params: dict, nominal: RobotModel) -> Controller:
    """The controller that params['controller'] names, configured (ConfigError on bad parameters)."""
    try:
        cls = CONTROLLERS[params["controller"]]
    except KeyError as err:
        raise ConfigError(f"controller: expected one of {', '.join(CONTROLLERS)}, got {params['controller']!r}") from err
    return cls(params, nominal)
