"""The ``areas`` and ``modes`` of a case file from a network model's electromechanical modes.

Each machine gets a signature: its coherent group in every mode written. Machines of one
signature form one area (its kinetic energy the sum of theirs, on each machine's own rating), so
every mode's two groups are unions of areas and the screening core's two-group reduction of each
mode is exactly the network's (:mod:`advisor.network.modes`). ``provenance`` records the model
file, its SHA-256, the operating point and the tool.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .model import NetworkModel
from .modes import NetworkMode

__all__ = ["area_members", "bus_areas", "case_fragment"]


def case_fragment(model: NetworkModel, modes: Sequence[NetworkMode]) -> dict[str, Any]:
    """``nominal_frequency_hz``, ``areas``, ``modes`` and ``provenance`` for a case file.

    Areas are named after their machines' buses (``buses_30_31``); modes after their kind and
    frequency (``inter-area-0.641hz``).
    """
    members = area_members(model, modes)
    names = list(members)
    area_of = np.empty(len(model.machine_names), dtype=int)
    for a, idx in enumerate(members.values()):
        area_of[idx] = a
    areas = {
        name: {"kinetic_energy_gws": round(float(model.machine_energy_j[idx].sum()) / 1e9, 6)}
        for name, idx in members.items()
    }
    out_modes = []
    for mode in modes:
        one = sorted({names[a] for a in area_of[mode.groups[0]]})
        two = sorted({names[a] for a in area_of[mode.groups[1]]})
        out_modes.append(
            {
                "name": f"{mode.kind}-{mode.frequency_hz:.3f}hz",
                "frequency_hz": round(mode.frequency_hz, 6),
                "damping_ratio": round(mode.damping_ratio, 6),
                "between": [one, two],
            }
        )
    provenance = {
        "model": model.source,
        "sha256": model.sha256 or "",
        "operating_point": (
            f"ANDES power flow in {model.operating_point['power_flow_iterations']} iterations, "
            f"load {model.operating_point['load_mw']:.1f} MW"
        ),
        "tool": f"ANDES {model.operating_point['andes']}, advisor modes",
        "inertia": "E = H S_n on each machine's own rating",
    }
    return {
        "nominal_frequency_hz": model.nominal_frequency_hz,
        "areas": areas,
        "modes": out_modes,
        "provenance": provenance,
    }


def area_members(model: NetworkModel, modes: Sequence[NetworkMode]) -> dict[str, np.ndarray]:
    """The areas :func:`case_fragment` writes for ``modes``: name -> indices of its machines."""
    g = len(model.machine_names)
    signature = np.zeros((g, len(modes)), dtype=int)
    for k, mode in enumerate(modes):
        signature[mode.groups[1], k] = 1
    keys, area_of = np.unique(signature, axis=0, return_inverse=True)
    area_of = np.asarray(area_of).ravel()
    out = {}
    for a in range(len(keys)):
        buses = sorted({str(b) for b in model.machine_bus[area_of == a]}, key=_bus_order)
        out["buses_" + "_".join(buses)] = np.flatnonzero(area_of == a)
    return out


def bus_areas(model: NetworkModel, modes: Sequence[NetworkMode]) -> dict:
    """The area of every bus (of :func:`area_members`): the one whose machines swing with the
    bus in every mode written.

    A bus swings with group 1 of a mode where the real part of its angle's mode shape is
    negative, as its machines do. A bus whose signature matches no area's (it sits between
    groups) goes to the area matching it in the most modes.
    """
    members = area_members(model, modes)
    machine_sig = np.zeros((len(model.machine_names), len(modes)), dtype=int)
    for k, mode in enumerate(modes):
        machine_sig[mode.groups[1], k] = 1
    area_sig = {name: machine_sig[idx[0]] for name, idx in members.items()}
    bus_sig = np.stack([(m.bus_shape.real < 0).astype(int) for m in modes], axis=1)
    out = {}
    for b, sig in zip(model.bus_ids, bus_sig, strict=True):
        out[b] = max(area_sig, key=lambda n, sig=sig: int((area_sig[n] == sig).sum()))
    return out


def _bus_order(b: str):
    return (0, int(b)) if b.isdigit() else (1, b)
