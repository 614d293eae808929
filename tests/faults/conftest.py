"""The fault cases print what they measured as one table at the end of the run."""

from __future__ import annotations

from .harness import RESULTS


def pytest_terminal_summary(terminalreporter):
    if not RESULTS:
        return
    tr = terminalreporter
    tr.section("faults: time to the safe state and data kept")
    tr.write_line(f"{'case':<44} {'detected':>10} {'safe state':>11} {'data kept':>34}  outcome")
    def seconds(r, key):
        v = r.get(key)
        return "-" if v is None else f"{v:.3f} s"

    for r in RESULTS:
        tr.write_line(f"{r['case']:<44} {seconds(r, 'detected_s'):>10} {seconds(r, 'safe_s'):>11} "
                      f"{r.get('kept', '-'):>34}  "
                      f"{r.get('outcome', '')}")
