"""``quadftc report`` on one reading: the claims table is filled from real flights and the figures exist."""

import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.processes

ROOT = Path(__file__).resolve().parents[1]


PLUG_IN = f"{ROOT / 'tests' / 'law_files' / 'my_laws.py'}:COMPILED"  # a law from a file, not registered


def test_report_one_reading(tmp_path):
    # the laws beyond the paper asked for: the paper's two, a registered plug-in (examples/laws) and one from a file
    r = subprocess.run([sys.executable, "-m", "quadftc", "report", "--airframes", "paper", "--references", "ramp",
                        "--yaw-inversions", "desired", "--resolution", "0.05", "--robustness-seeds", "1", "--laws",
                        f"cismc,pid,pd,{PLUG_IN}", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT, env={"PYTHONPATH": str(ROOT)})
    assert r.returncode == 0, r.stderr
    md = (tmp_path / "report.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| paper / ramp / yaw desired"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    # Ramp reading: gamma = 0.15 never reaches motor 1's cap (hover needs 399 < 680), so both complete: claim 2
    # does not reproduce; both stop just below the hover bound 0.5007 (grid 0.05: 0.45 ok, 0.5 crashes).
    assert cells[2].startswith("completed") and cells[3].startswith("completed")
    assert cells[4] == "0.45 / 0.45" and cells[5] == "0.5 / 0.5"
    assert cells[6] == "yes / no / no"
    assert "gamma > 0.5007" in md
    for fig in ("nofault", "gamma015", "survival"):
        assert (tmp_path / "figures" / f"{fig}-paper-ramp-desired-per-degree.png").stat().st_size > 1000

    # The robustness section: each axis's table and figure, a column pair per law asked for; its default cells (no
    # turbulence, nominal mass, exact state) are the same flights as the results table's no-fault column, flown there
    # by simulate, here by the batch; the plug-ins' are simulate's flights of them, with and without the fault
    nofault = [c.strip() for c in cells[1].split("/")]
    plug_ins = [_cells_of(law) for law in ("pd", PLUG_IN)]
    section = md[md.index("## Robustness"):]
    head = [c.strip() for c in section[section.index("| turbulence |"):].splitlines()[0].strip("|").split("|")]
    assert head == ["turbulence"] + [f"{name} {case}" for name in ("CISMC", "PID", "PD", "MY_LAWS.COMPILED")
                                     for case in ("no fault", "gamma 0.15")]
    for flag, values in (("turbulence", ["none", "light", "moderate", "severe"]),
                         ("mass-scale", ["0.8", "0.9", "1.0", "1.1", "1.2", "1.3"]),
                         ("state-noise", ["none", "mocap", "px4-ekf"])):
        table = section[section.index(f"| {flag} |"):].split("\n\n")[0].splitlines()[2:]
        assert [ln.split("|")[1].strip() for ln in table] == values
        default = next(ln for ln in table if ln.split("|")[1].strip() in ("none", "1.0"))
        cols = [c.strip() for c in default.strip("|").split("|")]
        assert cols[1] == f"100 % survived, {nofault[0]} m" and cols[3] == f"100 % survived, {nofault[1]} m"
        assert cols[5:9] == [c for pair in plug_ins for c in pair], (flag, cols)
        assert (tmp_path / "figures" / f"robustness-{flag}.png").stat().st_size > 1000


def _cells_of(law: str) -> tuple[str, str]:
    """The robustness cells of a law at the default world, one seed: simulate's flights without and with the fault."""
    from dataclasses import replace

    from quadftc.cli import build_parser
    from quadftc.lab.robustness import ROBUSTNESS_GAMMA
    from quadftc.lab.scenario import scenario_from_args
    from quadftc.lab.simulate import simulate
    from quadrotor.fault import Fault

    base = scenario_from_args(build_parser().parse_args(["simulate"])).with_controller(law)
    out = []
    for fault in (Fault("none"), Fault.hard_over(1, ROBUSTNESS_GAMMA, 10.0)):
        s = simulate(replace(base, fault=fault)).summary
        out.append(f"100 % survived, {s['rms_position_error_m']:.3f} m" if s["completed"] else "0 % survived, —")
    return out[0], out[1]
