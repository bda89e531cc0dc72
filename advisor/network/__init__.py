"""The planner's own network model (optional extra ``advisor[network]``, on ANDES).

:mod:`advisor.network.model` loads a dynamic case, runs its power flow and linearises it;
:mod:`advisor.network.modes` finds the electromechanical modes, their coherent groups and
two-group equivalents; :mod:`advisor.network.response` gives the frequency response of bus and
area frequencies to an active-power injection at a bus. Nothing here is imported by the core:
``import advisor`` works without ANDES.
"""

from __future__ import annotations

from .model import NetworkModel, load_network
from .modes import NetworkMode, electromechanical_modes
from .response import ModalResponse, frequency_response, modal_response

__all__ = [
    "ModalResponse",
    "NetworkMode",
    "NetworkModel",
    "electromechanical_modes",
    "frequency_response",
    "load_network",
    "modal_response",
]
