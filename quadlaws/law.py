"""The control-law interface: what a law declares so that every place a vehicle flies can run it.

A law is one :class:`Law` object, registered under the entry-point group ``quadftc.laws`` (:mod:`quadlaws.registry`)
or named as ``path/to/file.py:OBJECT``. It declares its gains (a dataclass read from YAML), the size of its state,
what it outputs, and its step, written one of two ways:

- ``step``: a compiled kernel (``quadrotor.jit.kernel``) with the signature of :func:`step_signature`; the batch
  sweep compiles one loop per law around it (:mod:`quadlaws.law_kernels`), so it runs at full speed;
- ``python``: a plain class ``cls(gains, airframe, dt)`` with ``reset()`` and ``update(t, x, ref) -> 4 values``
  (and, if it likes, an ``attitude_reference`` attribute (phi_d, theta_d) for the records), which runs wherever
  one vehicle flies and in the sweep one vehicle at a time.

The framework keeps the shared parts: the reference (Table 3 and its mission), the paper's actuator saturation
filter and the inverse mixer (Eq. 2) after a law that outputs the virtual control u = (F, tau_phi, tau_theta,
tau_psi), the motor range, and the verdict. A law that outputs motor w^2 itself (``output="w2"``) bypasses the
filter and the mixer. Hooks, all optional: ``allocate`` (a kernel that replaces the inverse mixer while it
returns True: fault-aware allocation), ``bumpless`` (initialise the law's state at a hand-over in flight: one
contract, :class:`Handover`),
``esc_period_us`` (the law reads ESC telemetry at that period), ``report`` (its findings, for summary.json),
``status`` (a cheap (motor, mode) pair a daemon polls every period) and ``counters`` (named slots of its state
that count events, reported beside the framework's own).

Each hook's form is a :class:`typing.Protocol` below (``Step``, ``Allocate``, ``Pack``, ``LoadGains``,
``Bumpless``, ``EscPeriod``, ``Report``, ``Status``; a plain Python law is a ``PythonLawClass``), so a type checker
holds a plug-in to the same contract the framework calls.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from quadlaws.gains import GainsError
from quadrotor.airframe import Airframe
from quadrotor.config_file import read_mapping

OUTPUTS = ("u", "w2")


class LawError(ValueError):
    pass


@dataclass(frozen=True)
class LawContext:
    """What a law's gains are resolved against: the controller's nominal airframe, its options and period."""

    airframe: Airframe
    config: Any  # quadlaws.controller.ControllerConfig
    dt: float


def step_signature(t: float, x: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
                   esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u: np.ndarray, att: np.ndarray) -> None:
    """The compiled step's arguments (this function only documents them).

    t: mission time, s. x: measured state [phi, dphi, theta, dtheta, psi, dpsi, x, dx, y, dy, z, dz] (ENU,
    quadrotor.model). ref: the reference [x, y, z, dx, dy, dz, ddx, ddy, ddz, psi] at t. prm: the law's
    parameter vector (``Law.pack`` of its gains). p: the airframe's model parameters (quadrotor.model.P_*).
    dt: control period, s. esc: [rpm1..rpm4, fresh] of the last ESC telemetry (fresh = 1.0 in a period that
    brought one). w2: the motor commands of the last period (read only). st: the law's state (``n_state``
    values, zero at the start; the law owns it). Writes u (4: the virtual control, or motor w^2 for
    ``output="w2"``) and att (2: phi_d, theta_d if the law has attitude references, for the records).
    """


class Step(Protocol):
    """A compiled step: the arguments of :func:`step_signature`, written into ``u`` and ``att``."""

    def __call__(self, t: float, x: np.ndarray, ref: np.ndarray, prm: np.ndarray, p: np.ndarray, dt: float,
                 esc: np.ndarray, w2: np.ndarray, st: np.ndarray, u: np.ndarray, att: np.ndarray) -> None: ...


class Allocate(Protocol):
    """A compiled allocation (``quadlaws.law_kernels.no_allocation`` is the default): the motor w^2 for the
    filtered u_sat into ``w2_out``, True while it allocates (False: the inverse mixer of Eq. 2 does)."""

    def __call__(self, u_sat: np.ndarray, prm: np.ndarray, st: np.ndarray, w2_out: np.ndarray) -> bool: ...


class Pack(Protocol):
    """The gains as the float vector ``prm`` a compiled step reads, made once per flight."""

    def __call__(self, gains: Any, ctx: LawContext, /) -> np.ndarray: ...


class LoadGains(Protocol):
    """The gains from a file (None: the law's default), where the dataclass's YAML reading does not do."""

    def __call__(self, path: str | None, ctx: LawContext, /) -> Any: ...


class EscPeriod(Protocol):
    """The ESC telemetry period, us, the law reads at this control period (0: none)."""

    def __call__(self, gains: Any, control_period_us: int, /) -> int: ...


class Report(Protocol):
    """The law's findings at the end of a flight, from its state, for summary.json (JSON values)."""

    def __call__(self, st: np.ndarray, gains: Any, ctx: LawContext, /) -> dict[str, Any]: ...


class Status(Protocol):
    """A cheap (motor, mode) pair from the law's state that a daemon polls every period; (0, 0): nothing."""

    def __call__(self, st: np.ndarray, /) -> tuple[int, int]: ...


@dataclass(frozen=True)
class LawCommand:
    """What :attr:`Handover.probe` returns: the new law's command, attitude references and reference at the
    switch step, for a trial state."""

    u_cmd: np.ndarray  # (4,) the virtual control (or motor w^2, output="w2") before the saturation filter
    att: np.ndarray  # (2,) phi_d, theta_d (zero if the law writes none)
    ref: np.ndarray  # (10,) the reference at t


@dataclass(frozen=True, eq=False)
class Handover:
    """A switch of law in flight (the one ``bumpless`` contract): the new law's first command should equal
    ``u_sat``, the saturation filter's state, which the framework hands over as it is.

    A compiled law's hook (:class:`Bumpless`) sets ``state``, its own state (``n_state`` values, zero on entry; no
    framework offsets), and may try a state with ``probe`` (one control step of the real kernel, nothing kept). A
    plain Python law's optional ``bumpless(t, x, u_sat)`` method is told ``t``, ``x`` and ``u_sat``."""

    t: float  # mission time of the switch step, s
    x: np.ndarray  # the measured state at t (as Step's x)
    u_sat: np.ndarray  # (4,) the filter state the first command should equal (a copy)
    state: np.ndarray  # the new law's state, to set in place
    prm: np.ndarray  # the new law's parameter vector (Law.pack)
    gains: Any  # the new law's gains
    old_law: Law  # the law that flew until now
    old_state: np.ndarray  # its state (its own layout, a copy)
    old_attitude: tuple[float, float]  # the phi_d, theta_d it last commanded
    probe: Callable[[np.ndarray], LawCommand]


class Bumpless(Protocol):
    """A compiled law's hand-over hook (see :class:`Handover`)."""

    def __call__(self, handover: Handover, /) -> None: ...


class PythonLaw(Protocol):
    """A plain Python law, as built: ``update`` returns the 4 outputs (u, or motor w^2 with output="w2"). It may
    also have an ``attitude_reference`` attribute (phi_d, theta_d) and a ``bumpless(t, x, u_sat)`` method."""

    def reset(self) -> None: ...

    def update(self, t: float, x: np.ndarray, ref: np.ndarray) -> Sequence[float] | np.ndarray: ...


class PythonLawClass(Protocol):
    """``Law.python``: the class, built once per flight with the gains, the nominal airframe and the period."""

    def __call__(self, gains: Any, airframe: Airframe, dt: float, /) -> PythonLaw: ...


def _type_name(tp: object) -> str:
    return getattr(tp, "__name__", str(tp))


def _convert(where: str, tp: object, v: object) -> object:
    """A YAML value for a field of type ``tp``, or GainsError naming the key, the value and what is allowed."""
    origin = typing.get_origin(tp)
    if tp is float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: a finite number")
        return float(v)
    if tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: an integer")
        return v
    if tp is bool:
        if not isinstance(v, bool):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: true or false")
        return v
    if tp is str:
        if not isinstance(v, str):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: a string")
        return v
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(v, (list, tuple)):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: a list")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(f"{where}[{i}]", args[0], x) for i, x in enumerate(v))
        if len(v) != len(args):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: a list of {len(args)}")
        return tuple(_convert(f"{where}[{i}]", a, x) for i, (a, x) in enumerate(zip(args, v, strict=True)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(v, dict):
            raise GainsError(f"{where} = {v!r} is not allowed; allowed: a mapping of "
                             f"{', '.join(f.name for f in dataclasses.fields(tp))}")
        return gains_from_mapping(tp, v, where)  # type: ignore[arg-type]
    if isinstance(tp, types.UnionType) or origin is typing.Union:
        if v is None and type(None) in typing.get_args(tp):
            return None
        return _convert(where, next(a for a in typing.get_args(tp) if a is not type(None)), v)
    return v


def _check_allowed(where: str, f: dataclasses.Field, v: object) -> None:
    """``field(metadata={"allowed": (lo, hi)})`` (a closed range) or ``{"allowed": ("a", "b", ...)}`` (choices)."""
    allowed = f.metadata.get("allowed")
    if allowed is None:
        return
    if isinstance(v, (int, float)) and not isinstance(v, bool) and len(allowed) == 2 \
            and all(isinstance(a, (int, float)) for a in allowed):
        lo, hi = allowed
        if not lo <= v <= hi:
            raise GainsError(f"{where} = {v!r} is out of range; allowed [{lo:g}, {hi:g}]")
    elif v not in allowed:
        raise GainsError(f"{where} = {v!r} is not known; allowed: {', '.join(map(str, allowed))}")


def gains_from_mapping(cls: type, data: dict, where: str = "gains") -> Any:
    """An instance of the gains dataclass ``cls`` from a YAML mapping: unknown keys, wrong types, values out of a
    field's ``allowed`` metadata and errors raised by its ``__post_init__`` all name the key and the value."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    extra = sorted(set(data) - set(fields))
    if extra:
        raise GainsError(f"{where}: unknown key {extra[0]!r}; allowed: {', '.join(fields)}")
    kw: dict[str, object] = {}
    for name, f in fields.items():
        key = f"{where}: {name}" if where else name
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise GainsError(f"{key} is missing ({_type_name(hints[name])})")
            continue
        v = _convert(key, hints[name], data[name])
        _check_allowed(key, f, v)
        kw[name] = v
    try:
        return cls(**kw)
    except (ValueError, TypeError) as exc:
        raise GainsError(f"{where}: {exc}") from None


def gains_as_dict(gains: object) -> dict[str, Any]:
    """The gains whole, as plain JSON values."""
    if hasattr(gains, "as_dict"):
        return gains.as_dict()  # type: ignore[no-any-return]
    if dataclasses.is_dataclass(gains):
        return dataclasses.asdict(gains)  # type: ignore[arg-type]
    return {}


def gains_schema(cls: type | None) -> list[dict[str, object]]:
    """[{name, type, default, allowed}] for ``quadftc laws``."""
    if cls is None or not dataclasses.is_dataclass(cls):
        return []
    hints = typing.get_type_hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default: object = f.default
        if f.default is dataclasses.MISSING:
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else None
        rows.append({"name": f.name, "type": _type_name(hints[f.name]).replace("typing.", ""), "default": default,
                     "allowed": f.metadata.get("allowed")})
    return rows


def _empty(_gains: object, _ctx: LawContext) -> np.ndarray:
    return np.zeros(0)


@dataclass(frozen=True, eq=False)
class Law:
    """A control law. ``gains`` is the gains dataclass; ``default_gains`` a YAML file read when none is given.

    ``load_gains(path, ctx)`` overrides the default reading (the built-ins keep their historical YAML layouts);
    ``pack(gains, ctx)`` turns the gains into the float vector a compiled step reads (``prm``)."""

    name: str
    gains: type | None = None
    default_gains: Path | str | None = None
    n_state: int = 0
    output: str = "u"
    step: Step | None = None
    python: PythonLawClass | None = None
    pack: Pack = _empty
    load_gains: LoadGains | None = None
    allocate: Allocate | None = None
    bumpless: Bumpless | None = None
    esc_period_us: EscPeriod | None = None
    report: Report | None = None
    status: Status | None = None
    counters: dict[str, int] = field(default_factory=dict)
    summary: str = ""
    gains_doc: str = ""  # the gains file's layout in words, where the dataclass's fields do not tell it
    source: str = ""  # filled in by the registry: the distribution or file it came from

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise LawError(f"law name {self.name!r} is not allowed; allowed: a non-empty string")
        if self.output not in OUTPUTS:
            raise LawError(f"law {self.name}: output {self.output!r} is not known; allowed: {', '.join(OUTPUTS)}")
        if (self.step is None) == (self.python is None):
            raise LawError(f"law {self.name}: give exactly one of step (a compiled kernel) or python (a class)")
        if self.python is not None and not (hasattr(self.python, "update") and hasattr(self.python, "reset")):
            cls = getattr(self.python, "__name__", self.python)
            raise LawError(f"law {self.name}: python class {cls} needs reset() and update()")
        if not (isinstance(self.n_state, int) and self.n_state >= 0):
            raise LawError(f"law {self.name}: n_state {self.n_state!r} is not allowed; allowed: an integer >= 0")
        if self.gains is not None and not dataclasses.is_dataclass(self.gains):
            raise LawError(f"law {self.name}: gains {self.gains!r} must be a dataclass")

    @property
    def compiled(self) -> bool:
        return self.step is not None

    def read_gains(self, path: str | Path | None, ctx: LawContext) -> Any:
        """The law's gains from ``path`` (or its default file, or the dataclass's defaults)."""
        if self.load_gains is not None:
            return self.load_gains(str(path) if path else None, ctx)
        if self.gains is None:
            if path:
                raise GainsError(f"law {self.name} takes no gains; {path} is not used")
            return None
        p = path or self.default_gains
        if p is None:
            return gains_from_mapping(self.gains, {}, f"{self.name} gains")
        return gains_from_mapping(self.gains, read_mapping(Path(p), "gains", GainsError), str(p))

    def with_source(self, source: str) -> Law:
        return dataclasses.replace(self, source=source)
