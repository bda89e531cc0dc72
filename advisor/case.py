"""Case files: the schema, loading by path or packaged name, and errors with field paths.

A case is a YAML file (schema v1 or v2, documented in ``docs/case-format.md``; v2 adds the
placement fields: sites' capacities and jobs' candidate sites). Loading validates every
field with pydantic (unknown keys are errors, so a typo is never ignored), then checks that every
name a field refers to exists. Any problem is raised as :class:`advisor.errors.CaseError` naming
the file, the field path and the value. This module knows no physics.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    PrivateAttr,
    Tag,
    ValidationError,
    field_validator,
)

from .errors import CaseError, Problem
from .forcing import GPU_CATALOGUE, GpuModel

__all__ = [
    "AccumulationSchedule",
    "Area",
    "Case",
    "Costs",
    "GpuModelSpec",
    "Job",
    "Mode",
    "NetworkGrid",
    "OptionsSchedule",
    "PaddingSchedule",
    "PowerSmoothing",
    "ScheduleOption",
    "Site",
    "Startup",
    "ValidatedOutput",
    "Validation",
    "load_case",
    "packaged_cases",
    "read_case_data",
]


def _whole_number(minimum: int):
    """Accept 100000.0 for 100000 (YAML writers emit both); 1.5 and True stay errors."""

    def check(v: Any) -> Any:
        if isinstance(v, float) and v.is_integer():
            if v < minimum:
                msg = f"input should be greater than or equal to {minimum}"
                raise ValueError(msg)
            return int(v)
        return v

    return BeforeValidator(check)


def _group(v: Any) -> Any:
    """Accept a bare area name for a group of one: ``between: [north, south]``."""
    if isinstance(v, list):
        return [[g] if isinstance(g, str) else g for g in v]
    return v


Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
OpenUnit = Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]
MarginShare = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class Area(_Strict):
    """An area (a coherent group of machines, or part of one)."""

    kinetic_energy_gws: Positive = Field(description="Stored kinetic energy H·S [GW s].")


def _interval_or_scalar(v: Any) -> str:
    """The tag of a mode field's value: ``"interval"`` for a list ``[lo, hi]``, else
    ``"scalar"`` (whose own validation says what is wrong with it)."""
    return "interval" if isinstance(v, (list, tuple)) else "scalar"


def _ordered_interval(v: list[float]) -> list[float]:
    if v[0] > v[1]:
        msg = "an interval must be [lo, hi] with lo <= hi"
        raise ValueError(msg)
    return v


def _interval_of(bound: Any):
    """A scalar of type ``bound``, or an interval ``[lo, hi]`` of two such numbers, lo <= hi."""
    interval = Annotated[
        list[bound], Field(min_length=2, max_length=2), AfterValidator(_ordered_interval)
    ]
    return Annotated[
        Annotated[bound, Tag("scalar")] | Annotated[interval, Tag("interval")],
        Discriminator(_interval_or_scalar),
    ]


#: The tags of :func:`_interval_of`'s union, which are no part of a field path.
_INTERVAL_TAGS = {"scalar", "interval"}


class Mode(_Strict):
    """An electromechanical mode reduced to two coherent groups of areas.

    ``frequency_hz`` and ``damping_ratio`` are each a number or an interval ``[lo, hi]`` (an
    uncertain mode: the screen and the plan hold for every mode in the box,
    :func:`advisor.grid.worst_case_mode`). Read them through :attr:`frequency_bounds_hz`,
    :attr:`damping_bounds` and the midpoints :attr:`nominal_frequency_hz`,
    :attr:`nominal_damping_ratio`; the fields themselves may be lists.
    """

    name: Name
    frequency_hz: _interval_of(Positive) = Field(
        description="Modal frequency f_k [Hz], or an interval [lo, hi] of it."
    )
    damping_ratio: _interval_of(OpenUnit) = Field(
        description="Modal damping ratio ζ_k in (0, 1) [-], or an interval [lo, hi] of it."
    )
    between: Annotated[list[list[Name]], BeforeValidator(_group)] = Field(
        min_length=2, max_length=2, description="[[areas of group 1], [areas of group 2]]."
    )
    # the planning margin of this mode, in place of the case's (docs/case-format.md)
    planning_margin_share: MarginShare | None = Field(
        None, description="Margin kept below the limit on this mode, share of the limit [-]."
    )
    planning_margin_mhz: NonNegative | None = Field(
        None, description="Margin kept below the limit on this mode [mHz]."
    )

    @field_validator("between")
    @classmethod
    def _groups_not_empty(cls, v: list[list[str]]) -> list[list[str]]:
        if any(len(g) == 0 for g in v):
            msg = "each of the two groups needs at least one area"
            raise ValueError(msg)
        return v

    @property
    def uncertain(self) -> bool:
        """True when the frequency or the damping is given as an interval."""
        return isinstance(self.frequency_hz, list) or isinstance(self.damping_ratio, list)

    @property
    def frequency_bounds_hz(self) -> tuple[float, float]:
        """``(lo, hi)`` of the modal frequency, equal for a scalar [Hz]."""
        return _bounds(self.frequency_hz)

    @property
    def damping_bounds(self) -> tuple[float, float]:
        """``(lo, hi)`` of the damping ratio, equal for a scalar [-]."""
        return _bounds(self.damping_ratio)

    @property
    def nominal_frequency_hz(self) -> float:
        """The frequency, or its interval's midpoint [Hz] (what a simulation runs at)."""
        return 0.5 * sum(self.frequency_bounds_hz)

    @property
    def nominal_damping_ratio(self) -> float:
        """The damping ratio, or its interval's midpoint [-]."""
        return 0.5 * sum(self.damping_bounds)


def _bounds(value: float | list[float]) -> tuple[float, float]:
    if isinstance(value, list):
        return float(value[0]), float(value[1])
    return float(value), float(value)


class GpuModelSpec(_Strict):
    """A GPU model a case defines (or overrides)."""

    tdp_w: Positive = Field(description="Compute-phase board power [W].")
    idle_w: NonNegative = Field(description="Communication-phase board power [W].")


class Site(_Strict):
    """A data-centre site: where its power enters the grid."""

    area: Name
    efficiency: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = Field(
        0.9, description="Power-chain efficiency grid intake to GPU board in (0, 1] [-]."
    )
    bus: Annotated[int, Field(ge=0)] | Name | None = Field(
        None, description="Bus of the site in a network model (its number or name)."
    )
    capacity_gpus: Annotated[int, Field(ge=1, le=10**9), _whole_number(1)] | None = Field(
        None, description="Most GPUs planned at the site, all jobs together [GPUs] (schema v2)."
    )
    capacity_mw: Positive | None = Field(
        None,
        description="Most grid-side peak power at the site: every job's compute-phase power "
        "through the site's efficiency, plus base_load_mw [MW] (schema v2).",
    )
    base_load_mw: NonNegative | None = Field(
        None, description="The site's other load (cooling, CPUs, storage) [MW] (schema v2)."
    )


class ScheduleOption(_Strict):
    """One admissible schedule of an ``options`` job."""

    iteration_period_s: Positive = Field(description="Iteration period T_iter [s].")
    duty: OpenUnit = Field(description="Compute duty in (0, 1) [-].")
    throughput: Positive = Field(description="Throughput relative to the request θ [-].")


class OptionsSchedule(_Strict):
    """An explicit list of schedules; the request is option 0 with θ = 1."""

    kind: Literal["options"]
    options: list[ScheduleOption] = Field(min_length=1)


class AccumulationSchedule(_Strict):
    """Gradient accumulation: T = g·micro_batch_s + allreduce_s, d = g·micro_batch_s / T."""

    kind: Literal["accumulation"]
    micro_batch_s: Positive = Field(description="Compute time of one micro-batch [s].")
    allreduce_s: Positive = Field(description="Communication (AllReduce) time per step [s].")
    steps: list[Annotated[int, Field(ge=1, le=100_000), _whole_number(1)]] = Field(
        min_length=2, max_length=2, description="[fewest, most] accumulation steps, inclusive."
    )
    requested_steps: Annotated[int, Field(ge=1), _whole_number(1)] = Field(
        description="Steps of the request."
    )

    @field_validator("steps")
    @classmethod
    def _ordered(cls, v: list[int]) -> list[int]:
        if v[0] > v[1]:
            msg = "must be [fewest, most] with fewest <= most"
            raise ValueError(msg)
        return v

    def period_s(self, steps: int | float) -> float:
        """Iteration period at ``steps`` accumulation steps [s]."""
        return steps * self.micro_batch_s + self.allreduce_s

    def duty(self, steps: int | float) -> float:
        """Compute duty at ``steps`` accumulation steps [-]."""
        return steps * self.micro_batch_s / self.period_s(steps)


class PaddingSchedule(_Strict):
    """Slowed by padding the communication phase: T in [request, max], t_comp fixed."""

    kind: Literal["padding"]
    max_iteration_period_s: Positive = Field(description="Longest admissible period [s].")


Schedule = Annotated[
    OptionsSchedule | AccumulationSchedule | PaddingSchedule, Field(discriminator="kind")
]


class PowerSmoothing(_Strict):
    """An NVML power-smoothing profile the job's GPUs run with (:mod:`advisor.smoothing`)."""

    floor_percent: Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)] = Field(
        description="Temporary floor, % of the TMP ceiling (the GPU model's tdp_w) [%]."
    )
    ramp_up_w_per_s: Positive = Field(description="Largest rise of the module power [W/s].")
    ramp_down_w_per_s: Positive = Field(description="Largest fall of the module power [W/s].")
    ramp_down_hysteresis_ms: NonNegative = Field(
        description="Hold after the demand falls, before the ramp down [ms]."
    )


class Startup(_Strict):
    """How the jobs start (read by the time-domain check only)."""

    stagger_s: NonNegative = Field(
        0.0,
        description="Start the jobs in the case's order, each this long after the one before; "
        "added to each job's own start_s [s].",
    )


class Job(_Strict):
    """A synchronous training job as requested, and what its owner can change."""

    name: Name
    site: Name = Field(description="Where the job was requested to run.")
    sites: list[Name] | None = Field(
        None,
        min_length=1,
        description="Where it may run instead, ``site`` among them; absent: only ``site`` "
        "(schema v2).",
    )
    gpu_model: Name = "H100"
    gpus: Annotated[int, Field(ge=1, le=10**9), _whole_number(1)] = Field(
        description="Requested cluster size [GPUs]."
    )
    iteration_period_s: Positive | None = Field(
        None, description="Training iteration period T_iter [s] (derived for accumulation)."
    )
    duty: OpenUnit | None = Field(
        None, description="Compute duty t_comp / T_iter in (0, 1) [-] (derived for accumulation)."
    )
    min_gpus: Annotated[int, Field(ge=0, le=10**9), _whole_number(0)] | None = Field(
        None, description="Smallest acceptable size [GPUs]; 0 = may be deferred."
    )
    priority: Positive = Field(1.0, description="Weight of this job's throughput [-].")
    start_s: NonNegative = Field(
        0.0, description="Start time in a simulation; idle floor before it [s]."
    )
    phase_s: NonNegative = Field(
        0.0, description="Where in its cycle the job starts (0: a compute phase) [s]."
    )
    schedule: Schedule | None = Field(None, description="What the owner can change.")
    power_smoothing: PowerSmoothing | None = Field(
        None, description="NVML power smoothing the job's GPUs run with."
    )

    @property
    def requested_period_s(self) -> float:
        """The requested iteration period [s], derived for an accumulation schedule."""
        if isinstance(self.schedule, AccumulationSchedule):
            return self.schedule.period_s(self.schedule.requested_steps)
        assert self.iteration_period_s is not None  # checked on loading
        return self.iteration_period_s

    @property
    def requested_duty(self) -> float:
        """The requested duty [-], derived for an accumulation schedule."""
        if isinstance(self.schedule, AccumulationSchedule):
            return self.schedule.duty(self.schedule.requested_steps)
        assert self.duty is not None  # checked on loading
        return self.duty

    @property
    def candidate_sites(self) -> list[str]:
        """The sites the job may run at, its requested ``site`` first."""
        if self.sites is None:
            return [self.site]
        return [self.site] + [s for s in self.sites if s != self.site]

    @property
    def smallest_gpus(self) -> int:
        """``min_gpus``, defaulting to the requested size [GPUs]."""
        return self.gpus if self.min_gpus is None else self.min_gpus


class NetworkGrid(_Strict):
    """A dynamic network model in place of the two-area reduction (``advisor[network]``).

    Every site gives its ``bus``; the screen then uses the network's own frequency response from
    each site's bus to every observed bus, to the centres of inertia of machine groups and to
    single machines' speeds. Without ``observe_groups``, ``observe_bus_areas`` and
    ``observe_machines``, the centres observed are the coherent groups of the network's
    inter-area modes (``advisor modes``). Machines and buses are checked against the model when
    it is loaded.
    """

    model: Literal["network"]
    case: Name = Field(description="ANDES case file or name (ieee39/ieee39_full.xlsx).")
    dyr: Name | None = Field(None, description="PSS/E dyr file beside a raw case.")
    observe_buses: list[Annotated[int, Field(ge=0)] | Name] = Field(
        default_factory=list, description="Buses whose frequency is checked."
    )
    observe_groups: dict[Name, list[Annotated[int, Field(ge=0)] | Name]] | None = Field(
        None,
        min_length=1,
        description="Machine groups whose centre-of-inertia frequency is checked: name -> "
        "machines (ANDES idx, e.g. GENROU_1) or buses (every machine there).",
    )
    observe_bus_areas: list[Annotated[int, Field(ge=0)] | Name] | None = Field(
        None, min_length=1, description="ANDES Bus.area areas whose centre of inertia is checked."
    )
    observe_machines: list[Annotated[int, Field(ge=0)] | Name] | None = Field(
        None,
        min_length=1,
        description="Single machines (ANDES idx, or the bus of one) whose speed is checked.",
    )

    @field_validator("observe_groups")
    @classmethod
    def _groups_not_empty(cls, v):
        for name, members in (v or {}).items():
            if not members:
                msg = f"group {name!r} names no machine"
                raise ValueError(msg)
        return v


class Costs(_Strict):
    """What the case weighs the remedies by, per day, in one currency.

    A remedy whose price is not given is listed with its physical quantities and no cost.
    """

    currency: Name = "USD"
    lost_throughput_per_gpu_hour: NonNegative | None = Field(
        None, description="Value of one GPU-hour of training not done [currency / GPU h]."
    )
    energy_per_mwh: NonNegative | None = Field(
        None, description="Price of energy drawn from the grid [currency / MWh]."
    )
    storage_power_per_kw_day: NonNegative | None = Field(
        None, description="Storage power rating, annualised capital per day [currency / kW d]."
    )
    storage_energy_per_kwh_day: NonNegative | None = Field(
        None, description="Storage energy capacity, annualised per day [currency / kWh d]."
    )
    move_per_gpu_day: NonNegative | None = Field(
        None,
        description="Price of one GPU running away from its requested site, per day "
        "[currency / GPU d] (schema v2).",
    )
    storage_round_trip_efficiency: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = Field(
        0.9, description="Energy out over energy in of the storage in (0, 1] [-]."
    )


class ValidatedOutput(_Strict):
    """One output of a validation study: how far the planner's model was from simulation."""

    output: Name = Field(
        description="The observed area (two-area grid) or network output (a bus, a centre of "
        "inertia) the error was measured at."
    )
    mode: Name | None = Field(
        None, description="The mode it was measured on; absent: every mode at that output."
    )
    error_share: MarginShare = Field(
        description="Worst model error over the study, share of the simulated response [-]."
    )
    amplitude_mw: Positive = Field(description="Swing amplitude the error was measured at [MW].")


class Validation(_Strict):
    """The planner's model against nonlinear simulation (``advisor validate --write-case``).

    Each output's ``error_share`` is the least planning margin the advisor accepts there, as a
    share of the limit (:mod:`advisor.margin`).
    """

    outputs: list[ValidatedOutput] = Field(min_length=1)
    source: str | None = Field(None, description="What was validated (model, command) [-].")


class Case(_Strict):
    """A screening case (schema v1, or v2 with the placement fields)."""

    schema_version: Literal[1, 2] = Field(
        1, description="1, or 2 for the placement fields (capacities, candidate sites)."
    )
    name: Name = "case"
    nominal_frequency_hz: Positive = 60.0
    max_deviation_mhz: Positive = 50.0
    rule: Literal["line", "envelope"] = "envelope"
    harmonics: Annotated[int, Field(ge=1, le=1000)] = 10
    scan_periods_s: list[Positive] = Field(default=[1.0, 10.0], min_length=2, max_length=2)
    areas: dict[Name, Area] = Field(min_length=1)
    modes: list[Mode] = Field(min_length=1)
    observe: list[Name] | None = Field(None, min_length=1)
    gpu_models: dict[Name, GpuModelSpec] = Field(default_factory=dict)
    sites: dict[Name, Site] = Field(min_length=1)
    jobs: list[Job] = Field(min_length=1)
    costs: Costs | None = Field(None, description="Prices the remedies are ranked by.")
    startup: Startup | None = Field(
        None, description="How the jobs start: the stagger between consecutive jobs."
    )
    grid: NetworkGrid | None = Field(
        None, description="Screen on a dynamic network model instead of the two-area reduction."
    )
    planning_margin_share: MarginShare | None = Field(
        None, description="Margin kept below the limit on every mode, share of the limit [-]."
    )
    planning_margin_mhz: NonNegative | None = Field(
        None, description="Margin kept below the limit on every mode [mHz]."
    )
    validation: Validation | None = Field(
        None, description="The model's validated error per output: the least margin accepted."
    )
    provenance: dict[Name, str | int | float] | None = Field(
        None,
        description="Where the grid's numbers come from (model file, its SHA-256, operating "
        "point); written by `advisor modes --write-case`, read by no computation.",
    )
    _source: str = PrivateAttr("")

    @property
    def source(self) -> str:
        """The file (or name) the case was read from; used in messages."""
        return self._source or self.name

    @field_validator("scan_periods_s")
    @classmethod
    def _increasing(cls, v: list[float]) -> list[float]:
        if not v[0] < v[1]:
            msg = "must be [shortest, longest] with shortest < longest"
            raise ValueError(msg)
        return v

    # ---- derived views (no physics) -------------------------------------------------------
    @property
    def observed_areas(self) -> list[str]:
        """Areas where the limit is checked: ``observe``, or every area hosting a site."""
        if self.observe is not None:
            return list(self.observe)
        hosting = {s.area for s in self.sites.values()}
        return [a for a in self.areas if a in hosting]

    def gpu(self, name: str) -> GpuModel:
        """The GPU model of that name: the case's own, else the built-in catalogue."""
        if name in self.gpu_models:
            spec = self.gpu_models[name]
            return GpuModel(spec.tdp_w, spec.idle_w, f"case {self.name!r}")
        return GPU_CATALOGUE[name]


# ---- reference checks -----------------------------------------------------------------------
def _duplicates(items: list[str]) -> list[tuple[int, str]]:
    seen: set[str] = set()
    out = []
    for i, x in enumerate(items):
        if x in seen:
            out.append((i, x))
        seen.add(x)
    return out


def _reference_problems(case: Case) -> list[Problem]:
    """Every dangling name, duplicate name and inconsistent grouping in a validated case."""
    problems: list[Problem] = []
    areas = set(case.areas)
    no_area = f"no such area (known: {', '.join(case.areas)})"
    for i, dup in _duplicates([m.name for m in case.modes]):
        problems.append(Problem(f"modes[{i}].name", "duplicate mode name", dup))
    for i, mode in enumerate(case.modes):
        for g, group in enumerate(mode.between):
            for j, area in enumerate(group):
                if area not in areas:
                    problems.append(Problem(f"modes[{i}].between[{g}][{j}]", no_area, area))
        both = set(mode.between[0]) & set(mode.between[1])
        for area in sorted(both):
            problems.append(Problem(f"modes[{i}].between", "area is in both groups", area))
        for g, group in enumerate(mode.between):
            for j, dup in _duplicates(group):
                problems.append(Problem(f"modes[{i}].between[{g}][{j}]", "area listed twice", dup))
        for field in ("frequency_hz", "damping_ratio"):
            value = getattr(mode, field)
            if case.grid is not None and isinstance(value, list):
                msg = (
                    "an interval belongs to a two-area mode; on a network grid the model's "
                    "uncertainty enters through its validated margin: give a number"
                )
                problems.append(Problem(f"modes[{i}].{field}", msg, value))
    if case.observe is not None:
        for i, area in enumerate(case.observe):
            if area not in areas:
                problems.append(Problem(f"observe[{i}]", no_area, area))
        for i, dup in _duplicates(case.observe):
            problems.append(Problem(f"observe[{i}]", "area listed twice", dup))
    for name, site in case.sites.items():
        if site.area not in areas:
            problems.append(Problem(f"sites.{name}.area", no_area, site.area))
        if case.grid is not None and site.bus is None:
            problems.append(
                Problem(f"sites.{name}.bus", "a site needs its bus on a network grid model")
            )
    problems.extend(_placement_problems(case))
    problems.extend(_margin_problems(case))
    for name, spec in case.gpu_models.items():
        if spec.idle_w > spec.tdp_w:
            problems.append(
                Problem(f"gpu_models.{name}.idle_w", "idle power exceeds tdp_w", spec.idle_w)
            )
    for i, job in enumerate(case.jobs):
        problems.extend(_job_problems(i, job))
    known_gpus = set(GPU_CATALOGUE) | set(case.gpu_models)
    for i, dup in _duplicates([j.name for j in case.jobs]):
        problems.append(Problem(f"jobs[{i}].name", "duplicate job name", dup))
    for i, job in enumerate(case.jobs):
        if job.site not in case.sites:
            known = ", ".join(case.sites)
            problems.append(Problem(f"jobs[{i}].site", f"no such site (known: {known})", job.site))
        if job.gpu_model not in known_gpus:
            problems.append(
                Problem(
                    f"jobs[{i}].gpu_model",
                    f"no such GPU model (known: {', '.join(sorted(known_gpus))})",
                    job.gpu_model,
                )
            )
    return problems


def _margin_problems(case: Case) -> list[Problem]:
    """Planning margins: share or mHz, not both, and each leaving some of the limit."""
    out: list[Problem] = []
    places = [("", case)] + [(f"modes[{i}].", m) for i, m in enumerate(case.modes)]
    for here, spec in places:
        share, mhz = spec.planning_margin_share, spec.planning_margin_mhz
        if share is not None and mhz is not None:
            out.append(
                Problem(
                    f"{here}planning_margin_share",
                    f"give planning_margin_share or {here}planning_margin_mhz, not both",
                    share,
                )
            )
        if mhz is not None and mhz >= case.max_deviation_mhz:
            out.append(
                Problem(
                    f"{here}planning_margin_mhz",
                    f"must be below the limit max_deviation_mhz {case.max_deviation_mhz:g}",
                    mhz,
                )
            )
    return out


#: The fields of schema v2 (placement), by where they sit.
_V2_SITE_FIELDS = ("capacity_gpus", "capacity_mw", "base_load_mw")


def _placement_problems(case: Case) -> list[Problem]:
    """Candidate sites and capacities: their names, and that they need schema v2."""
    problems: list[Problem] = []
    v2 = case.schema_version >= 2
    need = "needs schema_version: 2 (the placement fields)"
    for name, site in case.sites.items():
        for field in _V2_SITE_FIELDS:
            value = getattr(site, field)
            if value is not None and not v2:
                problems.append(Problem(f"sites.{name}.{field}", need, value))
        if (
            site.capacity_mw is not None
            and site.base_load_mw is not None
            and site.base_load_mw > site.capacity_mw
        ):
            problems.append(
                Problem(
                    f"sites.{name}.base_load_mw",
                    f"exceeds the site's capacity_mw {site.capacity_mw:g}",
                    site.base_load_mw,
                )
            )
    if case.costs is not None and case.costs.move_per_gpu_day is not None and not v2:
        problems.append(Problem("costs.move_per_gpu_day", need, case.costs.move_per_gpu_day))
    known = ", ".join(case.sites)
    for i, job in enumerate(case.jobs):
        if job.sites is None:
            continue
        if not v2:
            problems.append(Problem(f"jobs[{i}].sites", need, job.sites))
        for k, name in enumerate(job.sites):
            if name not in case.sites:
                problems.append(
                    Problem(f"jobs[{i}].sites[{k}]", f"no such site (known: {known})", name)
                )
        for k, dup in _duplicates(job.sites):
            problems.append(Problem(f"jobs[{i}].sites[{k}]", "site listed twice", dup))
        if job.site not in job.sites:
            problems.append(
                Problem(
                    f"jobs[{i}].sites", f"must include the job's own site {job.site!r}", job.sites
                )
            )
    return problems


def _missing_schedule_fields(data: dict[str, Any]) -> list[Problem]:
    """Jobs without a period or duty where their knob does not derive them (raw data)."""
    out = []
    jobs = data.get("jobs")
    if not isinstance(jobs, list):
        return out
    for i, job in enumerate(jobs):
        if not isinstance(job, dict):
            continue
        sched = job.get("schedule")
        if isinstance(sched, dict) and sched.get("kind") == "accumulation":
            continue
        for name in ("iteration_period_s", "duty"):
            if name not in job:
                out.append(Problem(f"jobs[{i}].{name}", "required field is missing"))
            elif job[name] is None:  # ``duty:`` with no value, or null: given as nothing
                out.append(Problem(f"jobs[{i}].{name}", "needs a value (it is empty)", None))
    return out


def _job_problems(i: int, job: Job) -> list[Problem]:
    """A job's schedule fields against its knob."""
    out: list[Problem] = []
    here = f"jobs[{i}]"
    sched = job.schedule
    if isinstance(sched, AccumulationSchedule):
        for name in ("iteration_period_s", "duty"):
            value = getattr(job, name)
            if value is not None:
                msg = "is derived from the accumulation schedule; remove it"
                out.append(Problem(f"{here}.{name}", msg, value))
        lo, hi = sched.steps
        if not lo <= sched.requested_steps <= hi:
            out.append(
                Problem(
                    f"{here}.schedule.requested_steps",
                    f"must lie within steps [{lo}, {hi}]",
                    sched.requested_steps,
                )
            )
    if (
        isinstance(sched, PaddingSchedule)
        and job.iteration_period_s is not None
        and sched.max_iteration_period_s < job.iteration_period_s
    ):
        out.append(
            Problem(
                f"{here}.schedule.max_iteration_period_s",
                f"must be at least the requested iteration_period_s {job.iteration_period_s:g}",
                sched.max_iteration_period_s,
            )
        )
    if job.min_gpus is not None and job.min_gpus > job.gpus:
        out.append(
            Problem(f"{here}.min_gpus", f"exceeds the requested gpus {job.gpus}", job.min_gpus)
        )
    return out


# ---- loading --------------------------------------------------------------------------------
class _UniqueKeyLoader(yaml.SafeLoader):
    """A SafeLoader that refuses a key given twice in one mapping."""


#: The same, parsed by libyaml where PyYAML was built with it (a 100-job case: 1.4 s in the pure
#: Python parser); errors are always reported by the pure Python one, whose messages and marks
#: the bad-input tests hold.
_FastUniqueKeyLoader = (
    type("_FastUniqueKeyLoader", (yaml.CSafeLoader,), {}) if yaml.__with_libyaml__ else None
)


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep=False):
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        mark = key_node.start_mark
        try:
            duplicate = key in seen
        except TypeError:  # a list or mapping used as a key
            msg = f"a key must be a name, not {type(key).__name__} {key!r}"
            raise yaml.constructor.ConstructorError(None, None, msg, mark) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(None, None, f"duplicate key {key!r}", mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


for _loader in (_UniqueKeyLoader, _FastUniqueKeyLoader):
    if _loader is not None:
        _loader.add_constructor(
            yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping
        )


_SCHEDULE_TAGS = {"options", "accumulation", "padding"}


def _field_path(loc: tuple[Any, ...]) -> str:
    out = ""
    for i, part in enumerate(loc):
        if i and loc[i - 1] == "schedule" and part in _SCHEDULE_TAGS:
            continue  # pydantic's discriminated-union tag, not a key of the file
        if i and loc[i - 1] in _FRACTIONS | {"frequency_hz"} and part in _INTERVAL_TAGS:
            continue  # a mode field's scalar-or-interval tag
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_FRACTIONS = {
    "duty",
    "damping_ratio",
    "efficiency",
    "storage_round_trip_efficiency",
    "planning_margin_share",
    "error_share",
}


def _looks_like_percent(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 1 < value <= 100


def _pydantic_problems(err: ValidationError) -> list[Problem]:
    problems = []
    for e in err.errors(include_url=False):
        loc = tuple(e["loc"])
        if len(loc) > 1 and loc[-1] in _INTERVAL_TAGS:
            loc = loc[:-1]  # a scalar mode field: its own name, for the hints below
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            problems.append(Problem(_field_path(loc), "unknown key (not in the case schema)"))
        elif e["type"] == "missing":
            problems.append(Problem(_field_path(loc), "required field is missing"))
        else:
            msg = msg[0].lower() + msg[1:] if msg else msg
            msg = msg.removeprefix("value error, ")
            value = e.get("input")
            if loc and loc[-1] in _FRACTIONS and _looks_like_percent(value):
                msg += f"; {loc[-1]} is a fraction, so {value:g} % is {value / 100:g}"
            problems.append(Problem(_field_path(loc), msg, value))
    return problems


def _key_problems(data: Any, path: str):
    """Mapping keys that are not strings (YAML reads unquoted 12, no, on as int or bool)."""
    if isinstance(data, dict):
        for key, value in data.items():
            if not isinstance(key, str):
                yield Problem(
                    path,
                    f"key {key!r} is not a name (YAML reads unquoted numbers and yes/no/on/off "
                    f"as numbers and booleans; quote it)",
                    key,
                )
                continue
            yield from _key_problems(value, f"{path}.{key}" if path else key)
    elif isinstance(data, list):
        for i, item in enumerate(data):
            yield from _key_problems(item, f"{path}[{i}]")


def packaged_dir() -> Path | None:
    """The folder of the files shipped with the package, or None.

    ``advisor/cases`` in an installed wheel (pyproject's force-include of ``cases/``), else the
    repository's ``cases/`` beside the package in a source checkout.
    """
    roots = [resources.files("advisor") / "cases", Path(__file__).resolve().parents[1] / "cases"]
    for root in roots:
        root = Path(str(root))
        if root.is_dir():
            return root
    return None


def packaged_cases() -> dict[str, Path]:
    """The case files shipped with the package, by name (file stem)."""
    root = packaged_dir()
    return {} if root is None else {p.stem: p for p in sorted(root.glob("*.yaml"))}


def _resolve(case: str | Path) -> Path:
    path = Path(case)
    if path.is_file():
        return path
    packaged = packaged_cases()
    if isinstance(case, str) and case in packaged:
        return packaged[case]
    if path.exists():
        raise CaseError.single(str(case), "", "is not a file")
    names = ", ".join(packaged) or "none"
    if path.suffix in (".yaml", ".yml") or len(path.parts) > 1:
        raise CaseError.single(str(case), "", "no such file")
    raise CaseError.single(
        str(case), "", f"no such file, and no packaged case of that name (packaged: {names})"
    )


def case_from_dict(data: Any, source: str = "<dict>") -> Case:
    """Validate a case given as plain data (as parsed from YAML).

    Raises
    ------
    CaseError
        Naming ``source``, each field path and value that is wrong.
    """
    if not isinstance(data, dict):
        raise CaseError.single(source, "", "a case file must hold a mapping of fields", data)
    problems = list(_key_problems(data, ""))
    if problems:
        raise CaseError(source, problems)
    missing = _missing_schedule_fields(data)
    try:
        case = Case.model_validate(data)
    except ValidationError as err:
        raise CaseError(source, _pydantic_problems(err) + missing) from None
    problems = missing + _reference_problems(case)
    if problems:
        raise CaseError(source, problems)
    case._source = source
    return case


def load_case(case: str | Path | Case) -> Case:
    """Load and validate a case from a YAML file or by packaged name.

    Parameters
    ----------
    case : str, pathlib.Path or Case
        A path to a YAML case file, the name of a packaged case (``"ieee39"``), or a case
        already loaded (returned as it is).

    Returns
    -------
    Case
        The validated case.

    Raises
    ------
    CaseError
        For a missing file, a YAML syntax error, a wrong type, an out-of-range value, an unknown
        key or a name that refers to nothing; the message names the file, field and value.

    Examples
    --------
    >>> load_case("ieee39").jobs[0].gpus
    100000
    """
    if isinstance(case, Case):
        return case
    data, source = read_case_data(case)
    return case_from_dict(data, source)


def read_case_data(case: str | Path) -> tuple[Any, str]:
    """The plain data of a case file (or packaged case), parsed but not validated.

    For a file that is to be completed before it is a case (``advisor modes --template``);
    :func:`load_case` validates it with :func:`case_from_dict`.

    Returns
    -------
    data : Any
        What the YAML holds.
    source : str
        The name to report problems under (the path, or the packaged name).

    Raises
    ------
    CaseError
        For a missing file or a YAML syntax error, naming the file.
    """
    path = _resolve(case)
    source = str(case) if not Path(case).is_file() else str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise CaseError.single(source, "", f"cannot read the file: {err}") from None
    if _FastUniqueKeyLoader is not None:
        try:
            return yaml.load(text, Loader=_FastUniqueKeyLoader), source
        except yaml.YAMLError:
            pass  # the pure Python parser below finds it again and says where
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.constructor.ConstructorError as err:
        # a duplicate or unhashable key (ours), or a tag a safe loader refuses
        raise CaseError.single(source, "", f"{_where(err.problem_mark)}{err.problem}") from None
    except yaml.reader.ReaderError as err:
        where = _where_offset(text, err.position)
        raise CaseError.single(source, "", f"{where}YAML syntax error: {err.reason}") from None
    except yaml.YAMLError as err:
        what = getattr(err, "problem", None) or str(err).replace("\n", " ")
        if "'\\t'" in what:
            what += " (indent with spaces, not tabs)"
        where = _where(getattr(err, "problem_mark", None))
        raise CaseError.single(source, "", f"{where}YAML syntax error: {what}") from None
    return data, source


def _where(mark: Any) -> str:
    return f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""


def _where_offset(text: str, position: int) -> str:
    before = text[:position]
    line = before.count("\n") + 1
    column = position - (before.rfind("\n") + 1) + 1
    return f"line {line}, column {column}: "
