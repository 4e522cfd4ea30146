"""docs/laws.md, step by step: its one-file law and gains file, written out, and each of its commands run."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.processes  # every test here runs the page's commands

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "laws.md").read_text()
# Shorter flights than the page's (the last --duration wins); everything else exactly as written.
SHORT = {"simulate": ["--duration", "8", "--no-plots"], "fly": ["--duration", "6", "--no-plots", "--no-progress"],
         "sweep": ["--duration", "5", "--gamma-min", "0.3", "--gamma-max", "0.35", "--no-progress"]}


def blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", DOC, re.S)


def command(name: str) -> list[str]:
    line = next(ln for b in blocks("sh") for ln in b.splitlines() if ln.startswith(f"quadftc {name} --controller my_"))
    return line.split()[1:]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("mine")
    for text in blocks("python") + blocks("yaml"):
        first = text.splitlines()[0]
        assert first.startswith("# "), first
        (d / first[2:].strip()).write_text(text)
    return d


def run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadftc", *argv, *SHORT.get(argv[0], [])], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_the_one_file_law_flies_in_process_with_its_gains(workdir):
    r = run(command("simulate"), workdir)
    assert r.returncode == 0, r.stderr
    s = json.loads((workdir / "flights" / "mine" / "summary.json").read_text())
    assert s["completed"] and s["rms_position_error_m"] < 0.05
    assert s["settings"]["law"]["kind"] == "python" and s["settings"]["law"]["source"].startswith("file ")
    assert s["settings"]["gains"] == {"kp_xy": 1.5, "kd_xy": 2.5, "kp_z": 4.0, "kd_z": 4.0, "kp_att": 100.0,
                                      "kd_att": 20.0}
    bad = workdir / "bad.yaml"
    bad.write_text("kp_xy: 200\n")
    argv = [*command("simulate"), "--gains", str(bad)]
    r = run(argv, workdir)
    assert r.returncode == 2 and f"{bad}: kp_xy = 200.0 is out of range; allowed [0, 100]" in r.stderr


def test_the_one_file_law_flies_through_the_stack(workdir):
    r = run([*command("fly"), "--out", "flights/stack"], workdir)
    assert r.returncode == 0, r.stderr
    s = json.loads((workdir / "flights" / "stack" / "summary.json").read_text())
    assert s["path"] == "stack" and s["controller"] == str(workdir / "my_law.py") + ":MyLaw"
    assert s["completed"] and s["settings"]["gains"]["kp_xy"] == 1.5


def test_the_one_file_law_sweeps_beside_a_built_in(workdir):
    r = run([*command("sweep"), "--out", "sw", "--json"], workdir)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) == {"my_law.py:MyLaw", "cismc"}
    doc = json.loads((workdir / "sw" / "sweep.json").read_text())
    assert doc["results"]["my_law.py:MyLaw"]["completed"] == [True, True]


def test_the_registered_example_is_listed_as_the_page_says():
    toml = blocks("toml")[0]
    assert toml.strip() in (ROOT / "examples" / "laws" / "pyproject.toml").read_text()
    r = subprocess.run([sys.executable, "-m", "quadftc", "laws", "--controller", "pd"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0 and "source: quadftc-example-laws" in r.stdout
