"""``quadftc demo``: the main job. Three comparisons through the real stack that tell the story in order.

1. The paper's experiment as the default reading gives it: the fault never bites, and both laws finish.
2. The step reading of Table 3 at gamma = 0.3: the fault bites, and the laws part (PID hits the ground).
3. Past the hover bound on the physical airframe: the passive laws cannot hover, active fault tolerance flies on.

Each case is one ``quadftc compare``; the demo adds a verdict table over all of them (printed, and written as
verdicts.md and verdicts.json), checks each verdict against the one the story expects, and says for each flight
whether the fault bit (``quadftc.lab.fault_effect``).
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from quadftc.cli import compare
from quadftc.lab.fault_effect import fault_effect
from quadftc.lab.flight_data import FlightData
from quadlaws.registry import display_name

DESCRIPTION = (
    "The main job: three CISMC-vs-PID comparisons through the real stack (sitl_plant + companion, lockstep), "
    "each a 'quadftc compare': (1) the paper's gamma = 0.15 on the ramped square, where the fault never bites; "
    "(2) the step reading at gamma = 0.3, where it bites and the laws part; (3) gamma = 0.9 on the physical "
    "airframe, past the hover bound, with AFTC. Writes OUT/<case>/ (compare.png, compare.md, compare.json, a "
    "flight directory per controller) and OUT/verdicts.md and verdicts.json. Exit 0 when every verdict is the one "
    "the story expects, 1 when one differs, 2 when a flight could not fly."
)


@dataclass(frozen=True)
class Case:
    name: str
    title: str
    flags: tuple[str, ...]
    story: str
    expected: dict[str, str]  # controller -> "completed" or "crashed"


CASES = (
    Case("paper", "The paper's experiment, read faithfully: gamma = 0.15, the ramped square",
         ("--controller", "cismc,pid", "--fault-motor", "1", "--gamma", "0.15", "--fault-time", "10"),
         "Motor 1's cap drops to 0.85 w2max at 10 s, but flying the ramped square (Table 3 interpolated between its "
         "points, the default reading) never asks a motor for much more than the 0.50 w2max of hover: the fault "
         "never bites and both laws finish. The paper puts the onset at 10 s, the square's first corner; the "
         "wiggle there is the corner, not the fault (the plots mark the two apart).",
         {"cismc": "completed", "pid": "completed"}),
    Case("step", "The step reading at gamma = 0.3: the fault bites, the laws part",
         ("--controller", "cismc,pid", "--fault-motor", "1", "--gamma", "0.3", "--fault-time", "10", "--reference",
          "step"),
         "Each Table 3 point held from its listed time: at 10 s the set-point jumps from the ground to the first "
         "corner (1.5 m across, 2 m up), the moment motor 1 loses 30 % of its range. The jump asks motor 1 for "
         "more than its new cap, so here the coincidence of onset and corner is the experiment: the fault bites, "
         "CISMC holds on (it gives up yaw), PID hits the ground. The same fault from 15 s, with the vehicle in "
         "hover, does next to nothing: both laws finish (PID touches the cap for one period, at the 30 s jump).",
         {"cismc": "completed", "pid": "crashed"}),
    Case("aftc", "Past the hover bound: gamma = 0.9 on the physical airframe, with active fault tolerance",
         ("--controller", "cismc,pid,aftc", "--airframe", "physical", "--fault-motor", "1", "--gamma", "0.9",
          "--fault-time", "15"),
         "With yaw held, hovering needs every motor at mg/(4b) = 0.50 w2max, so beyond gamma = 0.5007 no passive "
         "law can keep station. The onset at 15 s is mid-leg, apart from every corner. CISMC and PID go down "
         "within a second; AFTC detects the limited motor, gives up yaw and flies the square spinning.",
         {"cismc": "crashed", "pid": "crashed", "aftc": "completed"}),
)
CASE_NAMES = tuple(c.name for c in CASES)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="flights/demo", help="output directory")
    p.add_argument("--cases", default=",".join(CASE_NAMES), help=f"comma-separated cases: {', '.join(CASE_NAMES)}")
    p.add_argument("--no-check", action="store_true", help="do not run 'quadftc simulate' for the '= simulate' column")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _cases(text: str) -> list[Case]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in CASE_NAMES]
    if bad or not names:
        shown = ", ".join(bad) if bad else repr(text)
        raise ValueError(f"case {shown} is not known; allowed: {', '.join(CASE_NAMES)}")
    return [c for c in CASES if c.name in names]


def _compare_args(case: Case, out: Path, args: argparse.Namespace) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="quadftc compare")
    compare.add_arguments(p)
    extra = [*(["--no-check"] if args.no_check else []), *(["--no-plots"] if args.no_plots else [])]
    return p.parse_args([*case.flags, "--out", str(out), *extra])


def _flight_row(case: Case, law: str, row: dict[str, Any], flight_dir: Path) -> dict[str, Any]:
    verdict = row["verdict"]
    got = "completed" if verdict == "completed" else "not flown" if verdict == "NOT FLOWN" else "crashed"
    effect = None
    if got != "not flown" and (flight_dir / "flight.csv").is_file():
        summary = json.loads((flight_dir / "summary.json").read_text())
        effect = fault_effect(FlightData.load_csv(flight_dir / "flight.csv"), summary)
    return {"case": case.name, "controller": law, "expected": case.expected.get(law, "-"), "verdict": got,
            "as_expected": got == case.expected.get(law), "crash_time_s": row.get("crash_time_s"),
            "crash_reason": row.get("crash_reason"), "yaw_lost_s": row.get("yaw_lost_s"),
            "fault_bites_at_s": effect.first_at_cap_s if effect else None,
            "fault_effect": effect.words() if effect else "-", "rms_error_m": row.get("rms_error_m"),
            "equals_simulate": row.get("equals_simulate", "-"), "flight_dir": str(flight_dir)}


HEADER = ("case", "controller", "expected", "verdict", "crash t (s)", "crash reason", "yaw lost t (s)",
          "motor at its cap from (s)", "RMS err (m)", "= simulate")


def _cell(v: Any) -> str:
    return "-" if v is None else f"{v:.3f}" if isinstance(v, float) else str(v)


def table_lines(rows: list[dict[str, Any]]) -> list[str]:
    out = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(" --- " for _ in HEADER) + "|"]
    for r in rows:
        verdict = r["verdict"] + ("" if r["as_expected"] else " (NOT as expected)")
        bites = "never" if r["fault_bites_at_s"] is None and r["fault_effect"] != "-" else r["fault_bites_at_s"]
        out.append("| " + " | ".join(_cell(v) for v in (
            r["case"], display_name(r["controller"]), r["expected"], verdict, r["crash_time_s"], r["crash_reason"],
            r["yaw_lost_s"], bites, r["rms_error_m"], r["equals_simulate"])) + " |")
    return out


def run(args: argparse.Namespace) -> int:
    try:
        cases = _cases(args.cases)
    except ValueError as exc:
        print(f"quadftc demo: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    t0 = time.monotonic()
    rows: list[dict[str, Any]] = []
    codes = []
    for n, case in enumerate(cases, 1):
        print(f"\n=== {n}/{len(cases)} {case.name}: {case.title}\n{textwrap.fill(case.story, 100)}\n", flush=True)
        code = compare.run(_compare_args(case, out / case.name, args))
        codes.append(code)
        doc = json.loads((out / case.name / "compare.json").read_text())
        for r in doc["rows"]:
            rows.append(_flight_row(case, r["controller"], r, Path(doc["flights"][r["controller"]])))
    wall = time.monotonic() - t0
    lines = table_lines(rows)
    print(f"\n=== verdicts ({wall:.0f} s)\n" + "\n".join(lines))
    for r in rows:
        if r["fault_effect"] != "-":
            print(f"  {r['case']} {display_name(r['controller'])}: {r['fault_effect']}")
    md = ["# quadftc demo: the fault, when it bites, and what each law does", "",
          "Every flight through the real stack (`sitl_plant` + `companion` over UDP, lockstep), motor 1 hard-over: "
          "its w^2 capped at (1 - gamma) w2max from the onset on (docs/readings.md, #12). `= simulate`: the same "
          f"flags in-process give the same verdict bit for bit. Total wall time {wall:.0f} s.", "", *lines, ""]
    for n, case in enumerate(cases, 1):
        md += [f"## {n}. {case.title}", "", case.story, "", f"`quadftc compare {' '.join(case.flags)}`", "",
               f"![{case.name}]({case.name}/compare.png)", ""]
        md += [f"- {display_name(r['controller'])}: {r['fault_effect']}" for r in rows
               if r["case"] == case.name and r["fault_effect"] != "-"]
        md.append("")
    out.mkdir(parents=True, exist_ok=True)
    (out / "verdicts.md").write_text("\n".join(md))
    (out / "verdicts.json").write_text(json.dumps({"wall_time_s": wall, "rows": rows,
                                                   "cases": {c.name: {"title": c.title, "flags": list(c.flags),
                                                                      "expected": c.expected} for c in cases}},
                                                  indent=2, allow_nan=False) + "\n")
    print(f"demo directory: {out}  (verdicts.md, verdicts.json; per case compare.png, compare.md and the flights)")
    if any(c == 2 for c in codes):
        return 2
    return 0 if all(r["as_expected"] for r in rows) else 1
