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
returns True: fault-aware allocation), ``bumpless`` (initialise the law's state at a hand-over in flight),
``esc_period_us`` (the law reads ESC telemetry at that period), ``report`` (its findings, for summary.json),
``status`` (a cheap (motor, mode) pair a daemon polls every period) and ``counters`` (named slots of its state
that count events, reported beside the framework's own).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
    step: Callable[..., None] | None = None
    python: type | None = None
    pack: Callable[[Any, LawContext], np.ndarray] = _empty
    load_gains: Callable[[str | None, LawContext], Any] | None = None
    allocate: Callable[..., bool] | None = None
    bumpless: Callable[..., None] | None = None
    esc_period_us: Callable[[Any, int], int] | None = None
    report: Callable[[np.ndarray, Any, LawContext], dict[str, Any]] | None = None
    status: Callable[[np.ndarray], tuple[int, int]] | None = None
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
            raise LawError(f"law {self.name}: python class {self.python.__name__} needs reset() and update()")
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
