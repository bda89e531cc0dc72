"""A job's declaration of its schedule, as a scheduler carries it, read into a case-file job.

Slurm carries it as one token in the job's ``--comment`` or ``--extra``::

    advisor:T=2.4,d=0.8[,gpus=N][,min_gpus=N][,knob=pad:3.0][,site=S][,sites=S|S2][,gpu=H100]
            [,priority=P]

``T`` is the iteration period [s] and ``d`` the compute duty [-] (both required); ``knob=pad:Tmax``
lets the advisor pad the communication phase up to ``Tmax`` [s] (the case's ``padding``
schedule), ``knob=fixed`` (the default) lets it change nothing. The token may sit among other
text of the comment; it ends at the first blank. The same grammar is checked at submission by
``slurm/job_submit.lua`` (the two are tested on the same strings).

Kubernetes carries it as pod (or pod-template) annotations, one field each
(:data:`ANNOTATIONS`), e.g. ``advisor.grid/iteration-period-s: "2.4"``,
``advisor.grid/duty: "0.8"``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "ANNOTATIONS",
    "PREFIX",
    "Declaration",
    "DeclarationError",
    "find_declaration",
    "from_annotations",
    "parse_declaration",
]

#: The token's prefix in a Slurm comment or extra field.
PREFIX = "advisor:"

#: Kubernetes annotation of each declaration key.
ANNOTATIONS: dict[str, str] = {
    "T": "advisor.grid/iteration-period-s",
    "d": "advisor.grid/duty",
    "gpus": "advisor.grid/gpus",
    "min_gpus": "advisor.grid/min-gpus",
    "knob": "advisor.grid/knob",
    "site": "advisor.grid/site",
    "sites": "advisor.grid/sites",
    "gpu": "advisor.grid/gpu-model",
    "priority": "advisor.grid/priority",
}

# a decimal number as the Lua plugin accepts it (no hex, no inf/nan: tonumber would take them)
_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")
_INTEGER = re.compile(r"^[+-]?\d+$")
_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")
_TOKEN = re.compile(r"advisor:(\S*)")


class DeclarationError(ValueError):
    """A declaration that is missing, malformed or out of range.

    Parameters
    ----------
    where : str
        The field that holds it (``comment``, ``extra``, an annotation's key).
    key : str
        The declaration's key at fault (``T``, ``d``...), or ``""`` for the whole.
    message : str
        What is wrong, in words naming the field and value.
    """

    def __init__(self, where: str, key: str, message: str) -> None:
        super().__init__(message)
        self.where = where
        self.key = key
        self.message = message


@dataclass(frozen=True)
class Declaration:
    """A job's declared schedule and what its owner lets the advisor change.

    Attributes
    ----------
    iteration_period_s : float
        Training iteration period T [s].
    duty : float
        Compute duty t_comp / T in (0, 1) [-].
    gpus, min_gpus : int or None
        Size [GPUs] and smallest acceptable size [GPUs], when declared.
    max_iteration_period_s : float or None
        The padding knob's longest period [s]; None: the schedule is fixed.
    site, sites, gpu_model : str, list of str or None
        Where it runs, where it may run instead, its GPU model, when declared.
    priority : float or None
        Weight of its throughput [-], when declared.
    where : str
        The field it was read from.
    """

    iteration_period_s: float
    duty: float
    gpus: int | None = None
    min_gpus: int | None = None
    max_iteration_period_s: float | None = None
    site: str | None = None
    sites: list[str] | None = None
    gpu_model: str | None = None
    priority: float | None = None
    where: str = ""
    raw: dict[str, str] = field(default_factory=dict, compare=False)

    def job(
        self, name: str, *, site: str | None = None, gpus: int | None = None, gpu_model: str = ""
    ) -> dict[str, Any]:
        """The case-file job this declaration asks for, validated by the case schema.

        Parameters
        ----------
        name : str
            The job's name in the service (its ``job_id``).
        site, gpus, gpu_model
            Defaults for what the declaration does not say (the scheduler's own knowledge:
            the cluster's site, the allocation's GPU count [GPUs], the node's GPU model).

        Raises
        ------
        DeclarationError
            When no site or GPU count is known, or the schema refuses the job.
        """
        from pydantic import ValidationError

        from advisor.case import Job

        chosen_site = self.site or site
        if not chosen_site:
            raise DeclarationError(self.where, "site", f"{self.where}: no site declared or set")
        size = self.gpus if self.gpus is not None else gpus
        if size is None:
            raise DeclarationError(self.where, "gpus", f"{self.where}: no GPU count known")
        out: dict[str, Any] = {
            "name": name,
            "site": chosen_site,
            "gpus": size,
            "iteration_period_s": self.iteration_period_s,
            "duty": self.duty,
        }
        if self.sites:
            out["sites"] = list(self.sites)
        if self.gpu_model or gpu_model:
            out["gpu_model"] = self.gpu_model or gpu_model
        if self.min_gpus is not None:
            out["min_gpus"] = self.min_gpus
        if self.priority is not None:
            out["priority"] = self.priority
        if self.max_iteration_period_s is not None:
            out["schedule"] = {
                "kind": "padding",
                "max_iteration_period_s": self.max_iteration_period_s,
            }
        try:
            Job.model_validate(out)
        except ValidationError as exc:
            first = exc.errors()[0]
            path = ".".join(str(p) for p in first["loc"])
            msg = f"{self.where}: job field {path}: {first['msg']} (got {first.get('input')!r})"
            raise DeclarationError(self.where, path, msg) from None
        return out


def _number(where: str, key: str, text: str) -> float:
    if not _NUMBER.match(text):
        raise DeclarationError(where, key, f"{where}: {key}={text!r} is not a decimal number")
    value = float(text)
    if not math.isfinite(value):
        raise DeclarationError(where, key, f"{where}: {key}={text!r} is not finite")
    return value


def _integer(where: str, key: str, text: str, minimum: int) -> int:
    if not _INTEGER.match(text):
        raise DeclarationError(where, key, f"{where}: {key}={text!r} is not a whole number")
    value = int(text)
    if value < minimum:
        raise DeclarationError(
            where, key, f"{where}: {key}={text} is out of range (at least {minimum})"
        )
    return value


def _name(where: str, key: str, text: str) -> str:
    if not _NAME.match(text):
        raise DeclarationError(
            where, key, f"{where}: {key}={text!r} is not a name (letters, digits, _ . -)"
        )
    return text


def _build(where: str, pairs: Mapping[str, str]) -> Declaration:
    """A :class:`Declaration` from ``key -> text``, each checked; the one set of rules."""
    unknown = sorted(set(pairs) - set(ANNOTATIONS))
    if unknown:
        known = ", ".join(ANNOTATIONS)
        raise DeclarationError(
            where, unknown[0], f"{where}: unknown key {unknown[0]!r} (known: {known})"
        )
    for key in ("T", "d"):
        if key not in pairs:
            what = "iteration period [s]" if key == "T" else "compute duty"
            raise DeclarationError(where, key, f"{where}: {key} ({what}) is missing")
    period = _number(where, "T", pairs["T"])
    if period <= 0:
        raise DeclarationError(
            where, "T", f"{where}: T={pairs['T']} is out of range (a period > 0 s)"
        )
    duty = _number(where, "d", pairs["d"])
    if not 0 < duty < 1:
        raise DeclarationError(
            where, "d", f"{where}: d={pairs['d']} is out of range (a duty in (0, 1))"
        )
    gpus = _integer(where, "gpus", pairs["gpus"], 1) if "gpus" in pairs else None
    min_gpus = _integer(where, "min_gpus", pairs["min_gpus"], 0) if "min_gpus" in pairs else None
    if gpus is not None and min_gpus is not None and min_gpus > gpus:
        raise DeclarationError(
            where, "min_gpus", f"{where}: min_gpus={min_gpus} is out of range (at most gpus={gpus})"
        )
    max_period = None
    knob = pairs.get("knob", "fixed")
    if knob.startswith("pad:"):
        max_period = _number(where, "knob", knob[4:])
        if max_period < period:
            raise DeclarationError(
                where,
                "knob",
                f"{where}: knob={knob} is out of range (the longest period must be >= T={period})",
            )
    elif knob != "fixed":
        raise DeclarationError(
            where, "knob", f"{where}: knob={knob!r} is not 'fixed' or 'pad:<longest period s>'"
        )
    priority = None
    if "priority" in pairs:
        priority = _number(where, "priority", pairs["priority"])
        if priority <= 0:
            raise DeclarationError(
                where, "priority", f"{where}: priority={pairs['priority']} is out of range (> 0)"
            )
    site = _name(where, "site", pairs["site"]) if "site" in pairs else None
    sites = None
    if "sites" in pairs:
        sites = [_name(where, "sites", s) for s in re.split(r"[|,]", pairs["sites"])]
    gpu_model = _name(where, "gpu", pairs["gpu"]) if "gpu" in pairs else None
    return Declaration(
        iteration_period_s=period,
        duty=duty,
        gpus=gpus,
        min_gpus=min_gpus,
        max_iteration_period_s=max_period,
        site=site,
        sites=sites,
        gpu_model=gpu_model,
        priority=priority,
        where=where,
        raw=dict(pairs),
    )


def parse_declaration(text: str, where: str = "comment") -> Declaration:
    """Parse the ``advisor:`` token found in ``text`` (a Slurm comment or extra field).

    Raises
    ------
    DeclarationError
        Missing (no ``advisor:`` token), twice in one field, malformed (a pair without ``=``, a
        key twice, not a number) or out of range (T <= 0, d outside (0, 1), ...).
    """
    tokens = _TOKEN.findall(text or "")
    if not tokens:
        raise DeclarationError(where, "", f"{where}: no '{PREFIX}T=<s>,d=<duty>' declaration")
    if len(tokens) > 1:
        raise DeclarationError(where, "", f"{where}: the '{PREFIX}' declaration is there twice")
    pairs: dict[str, str] = {}
    for item in tokens[0].split(","):
        key, sep, value = item.partition("=")
        if not sep or not key or not value:
            raise DeclarationError(
                where, key, f"{where}: {item!r} is not key=value (in {PREFIX}{tokens[0]})"
            )
        if key in pairs:
            raise DeclarationError(where, key, f"{where}: {key} is declared twice")
        pairs[key] = value
    return _build(where, pairs)


def find_declaration(fields: Mapping[str, str | None]) -> Declaration:
    """The one declaration among several fields (Slurm: ``{"comment": ..., "extra": ...}``).

    A declaration in both fields must be the same; one in neither is missing.

    Raises
    ------
    DeclarationError
        Missing from every field, malformed in one, or different in two.
    """
    found: list[Declaration] = []
    for where, text in fields.items():
        if text and PREFIX in text:
            found.append(parse_declaration(text, where))
    if not found:
        names = " or ".join(fields)
        raise DeclarationError(
            names, "", f"no '{PREFIX}T=<s>,d=<duty>' declaration in the job's {names}"
        )
    first = found[0]
    for other in found[1:]:
        if other.raw != first.raw:
            raise DeclarationError(
                other.where,
                "",
                f"the declarations in {first.where} and {other.where} differ "
                f"({first.raw} against {other.raw})",
            )
    return first


def from_annotations(annotations: Mapping[str, str] | None) -> Declaration | None:
    """The declaration a Kubernetes object carries in its annotations (:data:`ANNOTATIONS`).

    Returns
    -------
    Declaration or None
        None when the object declares nothing (no ``advisor.grid/`` annotation at all).

    Raises
    ------
    DeclarationError
        Some annotations present but wrong or incomplete; ``where`` is the annotation's key.
    """
    annotations = annotations or {}
    pairs = {k: annotations[a] for k, a in ANNOTATIONS.items() if a in annotations}
    if not pairs:
        return None
    try:
        return _build("annotations", pairs)
    except DeclarationError as exc:
        key = ANNOTATIONS.get(exc.key, exc.key)
        msg = exc.message.replace("annotations:", f"annotation {key}:", 1)
        raise DeclarationError(key, exc.key, msg) from None
