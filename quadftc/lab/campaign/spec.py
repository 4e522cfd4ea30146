"""A campaign spec: the base scenario, the laws and the axes, validated and expanded into a table of flights.

An axis is any scenario flag by its long name (``gamma``, ``fault_time``, ``reference``, ...; ``motor`` is
short for ``fault_motor``), so every flag a new version of the scenario adds is an axis at once. Grid axes
(a list, or ``{from, to, step}``) multiply; sampled axes (``seeds: N``, ``NAME: {uniform: [a, b]}``) give each
cell the same N draws (common random numbers: every law and grid point meets the same worlds).

The draws come from the spec alone: draw r of sampled axis NAME is element r of
``numpy.random.Generator(PCG64(SeedSequence(seed, spawn_key=(crc32(NAME),))))`` sampling N values
(``.uniform(a, b, N)``; ``.integers(0, 2**31 - 1, N)`` for ``seeds``), with ``seed`` the spec's top-level
``seed`` (default 0).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import itertools
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from quadftc.lab.scenario import Scenario, ScenarioError, add_scenario_arguments, scenario_from_args
from quadlaws.law import LawError
from quadlaws.registry import get_law, is_file_spec, is_policy_spec, law_names

TOP_KEYS = ("base", "laws", "axes", "seed", "samples")
ALIASES = {"motor": "fault_motor", "law": "controller"}
# Flags that are not a property of a flight: the law comes from ``laws``.
NOT_AXES = ("controller",)
SEED_FLAG = "seed"  # the scenario's seed of turbulence and noise, when the scenario has one


class SpecError(ValueError):
    """A bad spec: the message names the key and what is allowed."""


def scenario_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    add_scenario_arguments(p)
    return p


@functools.cache
def scenario_flags() -> dict[str, argparse.Action]:
    """Every scenario flag by its dest (``fault_time`` for ``--fault-time``); shared, do not modify."""
    return {a.dest: a for a in scenario_parser()._actions if a.option_strings}


def _flag_name(key: str) -> str:
    name = str(key).replace("-", "_")
    return ALIASES.get(name, name)


def _repeated(action: argparse.Action) -> bool:
    """A flag given once per item (``--fault A --fault B``): its value is a tuple of items."""
    return isinstance(action, argparse._AppendAction)


def _default(action: argparse.Action) -> Any:
    return tuple(action.default or ()) if _repeated(action) else action.default


def _convert(where: str, action: argparse.Action, value: Any) -> Any:
    """A spec value as the flag's parser would take it from the command line."""
    if _repeated(action):
        items = value if isinstance(value, list) else [value]
        if not all(isinstance(v, (str, int, float)) and not isinstance(v, bool) for v in items):
            raise SpecError(f"{where}: {value!r} is not allowed; allowed: a value or a list of values for "
                            f"--{action.dest.replace('_', '-')}")
        return tuple(str(v) for v in items)
    if action.nargs == 0:  # store_true / store_false
        if not isinstance(value, bool):
            raise SpecError(f"{where}: {value!r} is not allowed; allowed: true or false")
        return value
    if isinstance(value, (list, dict)) or value is None:
        raise SpecError(f"{where}: {value!r} is not allowed; allowed: one value for --{action.dest.replace('_', '-')}")
    typ = action.type or str
    try:
        if typ is int and isinstance(value, float):
            if not value.is_integer():
                raise ValueError
            value = int(value)
        out = typ(value) if not (typ is str and isinstance(value, bool)) else str(value).lower()
    except (TypeError, ValueError):
        raise SpecError(f"{where}: {value!r} is not allowed; allowed: a {getattr(typ, '__name__', typ)}") from None
    if isinstance(out, float) and not math.isfinite(out):
        raise SpecError(f"{where}: {value!r} is not allowed; allowed: a finite number")
    if action.choices is not None and out not in action.choices:
        raise SpecError(f"{where}: {value!r} is not allowed; allowed: {', '.join(map(str, action.choices))}")
    return out


@dataclass(frozen=True)
class Axis:
    name: str  # as the spec spells it (the row's column)
    flag: str  # the scenario flag's dest
    values: tuple[Any, ...] = ()  # grid axes
    uniform: tuple[float, float] | None = None  # sampled axes
    seeds: bool = False

    @property
    def sampled(self) -> bool:
        return self.uniform is not None or self.seeds


@dataclass(frozen=True)
class Spec:
    base: dict[str, Any]
    laws: tuple[str, ...]
    axes: tuple[Axis, ...]
    seed: int = 0
    samples: int = 1
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def grid_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if not a.sampled)

    @property
    def sampled_axes(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.sampled)

    @property
    def n_cells(self) -> int:
        return len(self.laws) * math.prod(len(a.values) for a in self.grid_axes)

    @property
    def n_flights(self) -> int:
        return self.n_cells * self.samples

    def canonical(self) -> dict[str, Any]:
        """What defines the flights; two specs with equal canonical forms fly the same campaign."""
        return {"base": self.base, "laws": list(self.laws), "seed": self.seed, "samples": self.samples,
                "axes": [{"name": a.name, "flag": a.flag, "values": list(a.values),
                          "uniform": list(a.uniform) if a.uniform else None, "seeds": a.seeds} for a in self.axes]}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.canonical(), sort_keys=True).encode()).hexdigest()[:16]

    def column_names(self) -> list[str]:
        """The input columns of a row: law, sample, every axis under its own name, then every scenario flag."""
        return list(_column_names(self.axes))


@functools.cache
def _column_names(axes: tuple[Axis, ...]) -> tuple[str, ...]:
    axis_cols = [a.name for a in axes]
    flags = [f for f in scenario_flags() if f not in NOT_AXES and f not in axis_cols]
    return ("flight_id", "law", "sample", *axis_cols, *flags)


def _grid(where: str, action: argparse.Action, spec: dict[str, Any]) -> tuple[Any, ...]:
    missing = [k for k in ("from", "to", "step") if k not in spec]
    extra = [k for k in spec if k not in ("from", "to", "step")]
    if missing or extra:
        raise SpecError(f"{where}: a grid needs exactly from, to, step; "
                        f"{'missing ' + ', '.join(missing) if missing else 'unknown ' + ', '.join(map(str, extra))}")
    if action.type not in (int, float):
        raise SpecError(f"{where}: a grid needs a numeric flag; --{action.dest.replace('_', '-')} is not; "
                        "allowed: a list of values")
    try:
        lo, hi, step = (float(spec[k]) for k in ("from", "to", "step"))
    except (TypeError, ValueError):
        raise SpecError(f"{where}: from, to and step must be numbers") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and math.isfinite(step)) or step <= 0 or hi < lo:
        raise SpecError(f"{where}: grid from {spec['from']!r} to {spec['to']!r} step {spec['step']!r} is empty; "
                        "allowed: from <= to, step > 0")
    n = (hi - lo) / step
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise SpecError(f"{where}: step {spec['step']!r} does not divide [{spec['from']!r}, {spec['to']!r}]; "
                        "allowed: (to - from) a whole number of steps")
    if round(n) + 1 > 10_000_000:
        raise SpecError(f"{where}: {round(n) + 1} grid values; allowed at most 10 000 000")
    values = np.round(lo + step * np.arange(round(n) + 1), 10)
    return tuple(_convert(where, action, float(v)) for v in values)


def _axis(name: Any, value: Any, flags: dict[str, argparse.Action]) -> Axis:
    where = f"axes.{name}"
    if name == "seeds":
        if SEED_FLAG not in flags:
            raise SpecError(f"{where}: this scenario has no --{SEED_FLAG} flag (nothing random to seed); "
                            f"allowed axes: {', '.join(sorted(k for k in flags if k not in NOT_AXES))}")
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise SpecError(f"{where}: {value!r} is not allowed; allowed: a whole number of seeds >= 1")
        return Axis(name=SEED_FLAG, flag=SEED_FLAG, seeds=True)
    flag = _flag_name(name)
    if flag in NOT_AXES:
        raise SpecError(f"{where}: the law is not an axis; list the laws under 'laws'")
    if flag not in flags:
        raise SpecError(f"{where}: {name!r} is not a scenario flag; allowed: "
                        f"{', '.join(sorted(k for k in flags if k not in NOT_AXES))}, motor, seeds")
    action = flags[flag]
    if isinstance(value, list):
        if not value:
            raise SpecError(f"{where}: an empty list; allowed: one or more values")
        vals = tuple(_convert(f"{where}[{i}]", action, v) for i, v in enumerate(value))
        if len(set(vals)) != len(vals):
            raise SpecError(f"{where}: repeated values {list(value)!r}; allowed: distinct values")
        return Axis(name=str(name), flag=flag, values=vals)
    if isinstance(value, dict) and set(value) == {"uniform"}:
        u = value["uniform"]
        if action.type is not float:
            raise SpecError(f"{where}: uniform needs a real-valued flag; --{flag.replace('_', '-')} is not")
        if not (isinstance(u, list) and len(u) == 2 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                           and math.isfinite(v) for v in u) and u[0] <= u[1]):
            raise SpecError(f"{where}: uniform {u!r} is not allowed; allowed: [a, b] with a <= b")
        return Axis(name=str(name), flag=flag, uniform=(float(u[0]), float(u[1])))
    if isinstance(value, dict):
        return Axis(name=str(name), flag=flag, values=_grid(where, action, value))
    raise SpecError(f"{where}: {value!r} is not allowed; allowed: a list, {{from, to, step}} or {{uniform: [a, b]}}")


def parse_spec(doc: Any, laws_known: tuple[str, ...] | None = None) -> Spec:
    if not isinstance(doc, dict):
        raise SpecError(f"the spec is {type(doc).__name__}; allowed: a mapping with keys {', '.join(TOP_KEYS)}")
    unknown = [k for k in doc if k not in TOP_KEYS]
    if unknown:
        raise SpecError(f"{unknown[0]}: unknown key; allowed: {', '.join(TOP_KEYS)}")
    flags = scenario_flags()
    base_doc = doc.get("base") or {}
    if not isinstance(base_doc, dict):
        raise SpecError("base: allowed: a mapping of simulate flags by long name, e.g. {reference: ramp}")
    base: dict[str, Any] = {}
    for k, v in base_doc.items():
        flag = _flag_name(k)
        if flag in NOT_AXES:
            raise SpecError(f"base.{k}: the law is set by 'laws', not in base")
        if flag not in flags:
            raise SpecError(f"base.{k}: not a scenario flag; allowed: "
                            f"{', '.join(sorted(f for f in flags if f not in NOT_AXES))}")
        base[flag] = _convert(f"base.{k}", flags[flag], v)
    law_action = flags["controller"]
    known = laws_known or _known_laws()
    laws_doc = doc.get("laws", [law_action.default])
    if isinstance(laws_doc, str):
        laws_doc = [laws_doc]
    allowed = f"{', '.join(known)} or path/to/file.py:OBJECT or a policy file (path/to/policy.npz)"
    if not isinstance(laws_doc, list) or not laws_doc:
        raise SpecError(f"laws: {laws_doc!r} is not allowed; allowed: a list of {allowed}")
    laws_doc = [_policy_law(f"laws[{i}]", law) for i, law in enumerate(laws_doc)]
    for i, law in enumerate(laws_doc):
        if isinstance(law, str) and is_file_spec(law):  # as --controller takes it: relative to the working directory
            try:
                get_law(law)
            except LawError as exc:
                raise SpecError(f"laws[{i}]: {exc}") from None
        elif law not in known and not is_policy_spec(law):
            raise SpecError(f"laws[{i}]: {law!r} is not a known law; allowed: {allowed}")
    if len(set(laws_doc)) != len(laws_doc):
        raise SpecError(f"laws: repeated laws {laws_doc!r}; allowed: distinct laws")
    axes_doc = doc.get("axes") or {}
    if not isinstance(axes_doc, dict):
        raise SpecError("axes: allowed: a mapping of axis name to a list, {from, to, step} or {uniform: [a, b]}")
    axes = [_axis(k, v, flags) for k, v in axes_doc.items()]
    names = [a.flag for a in axes]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise SpecError(f"axes: two axes set --{dup.replace('_', '-')}; allowed: one axis per flag")
    for a in axes:
        if a.flag in base:
            raise SpecError(f"axes.{a.name}: also set in base; allowed: in one of them")
    seed = doc.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"seed: {seed!r} is not allowed; allowed: a whole number >= 0")
    samples = doc.get("samples")
    seeds_n = axes_doc.get("seeds")
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
        raise SpecError(f"samples: {samples!r} is not allowed; allowed: a whole number >= 1")
    if samples is not None and seeds_n is not None and samples != seeds_n:
        raise SpecError(f"samples: {samples} differs from axes.seeds: {seeds_n}; allowed: one count (or only one)")
    n_samples = int(seeds_n or samples or 1)
    spec = Spec(base=base, laws=tuple(laws_doc), axes=tuple(axes), seed=seed, samples=n_samples, raw=doc)
    if spec.n_flights > 100_000_000:
        raise SpecError(f"axes: {spec.n_flights} flights; allowed at most 100 000 000")
    return spec


def _policy_law(where: str, law: Any) -> Any:
    """A learned policy's file (quadlaws.policy) by its absolute path, as it travels to the workers; checked now."""
    if not (isinstance(law, str) and is_policy_spec(law)):
        return law
    try:
        return get_law(law).name
    except ValueError as exc:
        raise SpecError(f"{where}: {exc}") from None


def _known_laws() -> tuple[str, ...]:
    """The registered laws (entry-point group quadftc.laws): a law installed as a plug-in is a campaign's law."""
    return tuple(law_names())


def load_spec(path: Path) -> Spec:
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    return parse_spec(doc)


def sampled_values(spec: Spec, axis: Axis) -> np.ndarray:
    """The N draws of a sampled axis (see the module docstring)."""
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(spec.seed,
                                                                       spawn_key=(zlib.crc32(axis.name.encode()),))))
    if axis.seeds:
        return rng.integers(0, 2**31 - 1, spec.samples)
    assert axis.uniform is not None
    return rng.uniform(axis.uniform[0], axis.uniform[1], spec.samples)


def flight_table(spec: Spec) -> dict[str, list[Any]]:
    """Every flight's inputs, columns by name, in flight_id order: laws outermost, then the grid axes in the
    spec's order (the last fastest), then the sample."""
    flags = scenario_flags()
    defaults = {dest: _default(a) for dest, a in flags.items() if dest not in NOT_AXES}
    draws = {a.name: sampled_values(spec, a) for a in spec.sampled_axes}
    names = spec.column_names()
    axis_names = [a.name for a in spec.axes]
    flag_cols = names[3 + len(axis_names):]
    cols: dict[str, list[Any]] = {c: [] for c in names}
    fid = 0
    for law in spec.laws:
        for point in itertools.product(*(a.values for a in spec.grid_axes)):
            row = {**defaults, **spec.base, **{a.flag: v for a, v in zip(spec.grid_axes, point, strict=True)}}
            for r in range(spec.samples):
                for a in spec.sampled_axes:
                    v = draws[a.name][r]
                    row[a.flag] = int(v) if a.seeds else float(v)
                cols["flight_id"].append(fid)
                cols["law"].append(law)
                cols["sample"].append(r)
                for a in spec.axes:
                    cols[a.name].append(row[a.flag])
                for c in flag_cols:
                    cols[c].append(row[c])
                fid += 1
    return cols


def flight_flags(spec: Spec, cols: dict[str, list[Any]], i: int) -> dict[str, Any]:
    """Flight ``i``'s scenario flags, by dest (the law apart)."""
    out = {c: cols[c][i] for c in _column_names(spec.axes)[3 + len(spec.axes):]}
    out.update({a.flag: cols[a.name][i] for a in spec.axes})
    return out


def build_scenario(law: str, flags: dict[str, Any]) -> Scenario:
    args = {k: list(v) if isinstance(v, tuple) else v for k, v in flags.items()}
    return scenario_from_args(argparse.Namespace(controller=law, **args), law=law)


def _sub_spec(spec: Spec, law: str, pick: dict[str, Any]) -> Spec:
    axes = tuple(Axis(a.name, a.flag, (pick.get(a.name, a.values[0]),), a.uniform, a.seeds) if not a.sampled else a
                 for a in spec.axes)
    return Spec(spec.base, (law,), axes, spec.seed, 1, spec.raw)


def check_scenarios(spec: Spec) -> None:
    """Build a scenario for every value of every axis and every law (the others at their first value), so a bad
    value fails before any flight, naming the axis and the value."""
    picks: list[tuple[str, dict[str, Any]]] = [(law, {}) for law in spec.laws]
    picks += [(spec.laws[0], {a.name: v}) for a in spec.grid_axes for v in a.values[1:]]
    for law, pick in picks:
        sub = _sub_spec(spec, law, pick)
        cols = flight_table(sub)
        flags = flight_flags(sub, cols, 0)
        try:
            build_scenario(law, flags)
        except (ScenarioError, ValueError) as exc:
            where = ", ".join(f"axes.{k}={v!r}" for k, v in pick.items()) or (
                f"laws: {law}" if len(spec.laws) > 1 else "base")
            raise SpecError(f"{where}: {exc}") from None
