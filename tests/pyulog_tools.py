"""pyulog's command-line tools run on a ULog as a user would run them (``ulog_info``, ``ulog_params``,
``ulog_messages``, ``ulog2csv``): each must exit 0 and print no warning or error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

TOOLS = (("ulog_info", "pyulog.info", ["-v"]), ("ulog_params", "pyulog.params", []),
         ("ulog_messages", "pyulog.messages", []), ("ulog2csv", "pyulog.ulog2csv", ["-o"]))


def pyulog_tools_say_nothing_wrong(path: Path, csv_dir: Path) -> str:
    """Returns what ``ulog_info -v`` printed."""
    info = ""
    for tool, module, extra in TOOLS:
        argv = [str(path), *extra, *([str(csv_dir)] if tool == "ulog2csv" else [])]
        r = subprocess.run([sys.executable, "-c", f"import sys; from {module} import main; sys.argv[0] = {tool!r}; "
                            "sys.exit(main())", *argv], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, (tool, r.stdout, r.stderr)
        assert r.stderr == "", (tool, r.stderr)
        low = r.stdout.lower()
        assert "warn" not in low and "error" not in low, (tool, r.stdout)
        if tool == "ulog_info":
            info = r.stdout
    return info
