"""matplotlib is the ``plot`` extra: the daemons never import it, and the lab without it says how to install it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytestmark = pytest.mark.processes  # each test runs a fresh interpreter

# Run quadftc in a fresh interpreter in which "import matplotlib" fails as it does when it is not installed.
WITHOUT_MATPLOTLIB = ("import sys; sys.modules['matplotlib'] = None; from quadftc.cli import main; "
                      "sys.exit(main(sys.argv[1:]))")


def _quadftc_without_matplotlib(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", WITHOUT_MATPLOTLIB, *args], capture_output=True, text=True,
                          timeout=180)


def test_the_daemons_do_not_import_matplotlib() -> None:
    code = ("import sys, sitl_plant.cli, sitl_plant.autopilot, companion.cli, companion.daemon; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'quadftc')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "[]"


def test_a_flight_without_matplotlib_writes_everything_but_the_plots_and_says_how_to_get_them(tmp_path) -> None:
    r = _quadftc_without_matplotlib("simulate", "--duration", "1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    hint = [line for line in r.stderr.splitlines() if "matplotlib is not installed" in line]
    assert len(hint) == 1 and "pip install 'quadftc[plot]'" in hint[0]
    assert json.loads((tmp_path / "summary.json").read_text())["completed"] is True
    assert (tmp_path / "flight.csv").is_file()
    assert not list(tmp_path.glob("*.png"))


def test_the_report_without_matplotlib_refuses_in_one_line(tmp_path) -> None:
    r = _quadftc_without_matplotlib("report", "--out", str(tmp_path))
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "pip install 'quadftc[plot]'" in r.stderr
    assert not (tmp_path / "report.md").exists()
