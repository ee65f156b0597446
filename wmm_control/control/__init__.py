"""Control laws: PPF (17)-(25), MLNN (15)-(16), (34)-(43), ARC (33), (36), the proposed law (52) and (71)."""

from wmm_control.control.gains import PIDGains, spr_reason
from wmm_control.control.neural_ppf import AdaptiveState, Diagnostics, NeuralPPFController
from wmm_control.control.passivity_arc import PassivityARCController
from wmm_control.control.ppf import PPF
from wmm_control.errors import ConfigError

__all__ = ["PPF", "PIDGains", "spr_reason", "NeuralPPFController", "PassivityARCController", "AdaptiveState",
           "Diagnostics", "make_controller", "CONTROLLERS"]

CONTROLLERS = {"neural_ppf": NeuralPPFController, "passivity_arc": PassivityARCController}


def make_controller(params: dict, nominal):
    """The controller that params['controller'] names, configured (ConfigError on bad parameters)."""
    try:
        cls = CONTROLLERS[params["controller"]]
    except KeyError as err:
        raise ConfigError(f"controller: expected one of {', '.join(CONTROLLERS)}, got {params['controller']!r}") from err
    return cls(params, nominal)
