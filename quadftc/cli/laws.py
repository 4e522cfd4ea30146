"""``quadftc laws``: the registered control laws, where each comes from, and its gains."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from quadlaws.law import gains_schema
from quadlaws.registry import get_law, law_names

DESCRIPTION = ("List the control laws registered under the entry-point group quadftc.laws (quadftc's own and any "
               "installed package's), with their source, kind (compiled kernel or plain Python class), output (the "
               "virtual control u through the saturation filter and mixer, or motor w^2), state size and gains "
               "schema. With --controller path/to/file.py:OBJECT, describe that law instead. docs/laws.md tells how "
               "to write one.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--controller", default=None, metavar="NAME",
                   help="describe only this law (a registered name or path/to/file.py:OBJECT)")
    p.add_argument("--json", action="store_true", help="print the list as JSON")


def describe(name: str) -> dict[str, Any]:
    law = get_law(name)
    return {"name": law.name, "source": law.source, "kind": "compiled" if law.compiled else "python",
            "output": law.output, "state_size": law.n_state, "summary": law.summary,
            "default_gains": str(law.default_gains) if law.default_gains else None,
            "hooks": [h for h in ("allocate", "bumpless", "esc_period_us", "report", "status")
                      if getattr(law, h) is not None],
            "gains_layout": law.gains_doc or None, "gains": [] if law.gains_doc else gains_schema(law.gains)}


def run(args: argparse.Namespace) -> int:
    rows = []
    if args.controller:
        try:
            rows.append(describe(args.controller))
        except ValueError as exc:
            msg = f"--{exc}" if str(exc).startswith("controller ") else str(exc)
            print(f"quadftc laws: {msg}", file=sys.stderr)
            return 2
    for name in [] if args.controller else law_names():
        try:
            rows.append(describe(name))
        except ValueError as exc:  # a broken package does not hide the others
            rows.append({"name": name, "error": str(exc)})
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
        return 1 if any("error" in r for r in rows) else 0
    for r in rows:
        if "error" in r:
            print(f"{r['name']}: NOT LOADED: {r['error']}")
            continue
        hooks = f"; hooks: {', '.join(r['hooks'])}" if r["hooks"] else ""
        print(f"{r['name']}: {r['summary'] or '(no summary)'}")
        print(f"    source: {r['source']}")
        print(f"    {r['kind']}, outputs {r['output']}, state of {r['state_size']}{hooks}")
        if r["default_gains"]:
            print(f"    default gains: {r['default_gains']}")
        if r["gains_layout"]:
            print(f"    gains file: {r['gains_layout']}")
        for g in r["gains"]:
            allowed = f", allowed {g['allowed']}" if g["allowed"] is not None else ""
            default = g["default"]
            shown = "(array)" if hasattr(default, "shape") else repr(default)
            print(f"    gains.{g['name']}: {g['type']} = {shown}{allowed}")
    return 1 if any("error" in r for r in rows) else 0
