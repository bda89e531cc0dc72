"""The ``areas`` and ``modes`` of a case file from a network model's electromechanical modes.

Each machine gets a signature: its coherent group in every mode written (1, 2, or none when it
barely moves in that mode). Machines of one signature form one area (its kinetic energy the sum
of theirs, on each machine's own rating), so every mode's two groups are unions of areas and the
screening core's two-group reduction of each mode is exactly the network's
(:mod:`advisor.network.modes`: :math:`E_1, E_2` of the machines that swing). The machines that
swing in no written mode form one area of their own, named after their buses like any other and
in no mode's groups: every machine is in some area, and no mode's equivalent counts a machine the
mode does not swing. ``provenance`` records the model file, its SHA-256, the operating point and
the tool.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import CaseError
from .model import NetworkModel
from .modes import NetworkMode

#: The fields of a case :func:`case_fragment` writes; a template's own are replaced.
FRAGMENT_FIELDS = ("nominal_frequency_hz", "areas", "modes", "provenance")

__all__ = ["area_members", "bus_areas", "case_fragment", "merge_template"]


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


def merge_template(
    model: NetworkModel, modes: Sequence[NetworkMode], template: str, fragment: dict[str, Any]
) -> dict[str, Any]:
    """A whole case: a template's sites, jobs and limits with the network's areas and modes.

    The template needs only what the modes cannot supply; its ``areas``, ``modes``,
    ``nominal_frequency_hz`` and ``provenance`` may be left out and are replaced when given, and
    its ``observe`` (areas of its own) is dropped. A site that gives its ``bus`` is put in the
    area its bus swings with (:func:`bus_areas`; its ``area`` may then be left out); any other
    site must name an area written. The merged case is validated before it is returned.

    Parameters
    ----------
    model : NetworkModel
        The network the modes are of.
    modes : sequence of NetworkMode
        The modes written.
    template : str
        Path (or packaged name) of the template case file.
    fragment : dict
        :func:`case_fragment` of ``modes``.

    Raises
    ------
    CaseError
        Naming the template, the field and the value: a site's bus the model does not have, a
        site that can be placed in no area written, and everything :func:`case_from_dict`
        refuses in the merged case.
    """
    from ..case import case_from_dict, read_case_data

    data, source = read_case_data(template)
    if not isinstance(data, dict):
        raise CaseError.single(source, "", "a case file must hold a mapping of fields", data)
    rest = {k: v for k, v in data.items() if k not in FRAGMENT_FIELDS and k != "observe"}
    merged: dict[str, Any] = {"name": rest.pop("name")} if "name" in rest else {}
    merged.update({k: fragment[k] for k in FRAGMENT_FIELDS if k != "provenance"})
    merged.update(rest)
    merged["provenance"] = fragment["provenance"]
    where = bus_areas(model, modes)
    sites = merged.get("sites")
    for name, site in sites.items() if isinstance(sites, dict) else ():
        if not isinstance(site, dict):
            continue  # the validation below names it
        if site.get("bus") is not None:
            try:
                bus = model.bus_ids[model.bus_position(site["bus"])]
            except CaseError as err:
                msg = f"{err.problems[0].message} in {model.source}"
                raise CaseError.single(source, f"sites.{name}.bus", msg, site["bus"]) from None
            site["area"] = where[bus]
        elif site.get("area") not in fragment["areas"]:
            raise CaseError.single(
                source,
                f"sites.{name}.bus",
                "give the site its bus, so that it can be placed in the network's areas "
                f"(areas written: {', '.join(fragment['areas'])})",
            )
    case_from_dict(merged, f"{source} (with the areas and modes of {model.source})")
    return merged


def area_members(model: NetworkModel, modes: Sequence[NetworkMode]) -> dict[str, np.ndarray]:
    """The areas :func:`case_fragment` writes for ``modes``: name -> indices of its machines."""
    signature = _signatures(model, modes)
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

    A bus swings with group 2 of a mode where the real part of its angle's mode shape is
    negative, as its machines do, with group 1 otherwise. A bus whose signature matches no
    area's (it sits between groups) goes to the area matching it in the most modes, and among
    those to the one in the groups of the most modes: a bus (a site) is never put in an area a
    mode leaves out while another area matches it as well, since the screening core gives a
    site in such an area no coupling to that mode.
    """
    members = area_members(model, modes)
    machine_sig = _signatures(model, modes)
    area_sig = {name: machine_sig[idx[0]] for name, idx in members.items()}
    bus_sig = np.stack([np.where(m.bus_shape.real < 0, 2, 1) for m in modes], axis=1)
    out = {}
    for b, sig in zip(model.bus_ids, bus_sig, strict=True):
        out[b] = max(
            area_sig,
            key=lambda n, sig=sig: (int((area_sig[n] == sig).sum()), int((area_sig[n] > 0).sum())),
        )
    return out


def _signatures(model: NetworkModel, modes: Sequence[NetworkMode]) -> np.ndarray:
    """Each machine's group in each mode: 1, 2, or 0 where it barely moves, shape (G, K)."""
    signature = np.zeros((len(model.machine_names), len(modes)), dtype=int)
    for k, mode in enumerate(modes):
        signature[mode.groups[0], k] = 1
        signature[mode.groups[1], k] = 2
    return signature


def _bus_order(b: str):
    return (0, int(b)) if b.isdigit() else (1, b)
