"""Measure one benchmark again, alone, and put it into an existing `rig bench` JSON and its Markdown.

After a change that touches one benchmark (the estimators, say) the full run (ten minutes) need not
be repeated: `python -m bench.rerun estimators --seed 2026` (or the plant, the identifiers on the plant, the
closed loop: the rows a change of the plant makes stale). The JSON keeps every other benchmark as
the full run measured it, the summary table is rebuilt from it, and docs/benchmarks.md says which
rows were measured again, when and why.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

from rich.console import Console

from . import (
    batch_bench,
    campaign_bench,
    closed_loop_bench,
    daq_bench,
    estimators,
    identifiers,
    plant_lockstep,
    realtime_bench,
    runner,
)


def _config():
    from rig.config import load_config  # the configuration `rig bench` runs with by default
    return load_config(None)


def _closed_loop(quick: bool, seed: int, results: dict) -> dict:
    # the peer at the tolerance the plant row found as accurate as the kernel (as the full run does)
    plant = next((b for b in results["benchmarks"] if b["benchmark"] == "plant_lockstep"), {"rows": []})
    peer_rtol = next((r["rtol"] for r in plant["rows"] if r["kind"] == "peer"), None)
    return closed_loop_bench.run(_config(), quick=quick, peer_rtol=peer_rtol)


# (quick, seed, the results so far) -> the benchmark's fresh entry; the plant row before the closed
# loop, whose peer tolerance it takes
RERUNNABLE = {"estimators": lambda quick, seed, results: estimators.run(quick=quick, seed=seed),
              "campaign": lambda quick, seed, results: campaign_bench.run(quick=quick),
              "batch": lambda quick, seed, results: batch_bench.run(quick=quick, seed=seed),
              "plant_lockstep": lambda quick, seed, results: plant_lockstep.run(_config(), quick=quick),
              "identifiers": lambda quick, seed, results: identifiers.run(_config(), quick=quick),
              "closed_loop": _closed_loop,
              "daq": lambda quick, seed, results: daq_bench.run(_config(), quick=quick),
              "realtime": lambda quick, seed, results: realtime_bench.run(_config(), quick=quick)}


def rerun(results: dict, name: str, seed: int, why: str, command: str, quick: bool = False) -> dict:
    if name not in RERUNNABLE:
        raise ValueError(f"cannot re-run {name!r} alone; one of {sorted(RERUNNABLE)}")
    if results.get("quick") != quick:
        raise ValueError("the JSON is a " + ("quick" if results.get("quick") else "full") + " run: re-run it "
                         + ("with" if results.get("quick") else "without") + " --quick")
    fresh = RERUNNABLE[name](quick, seed, results)
    results["benchmarks"] = [fresh if b["benchmark"] == name else b for b in results["benchmarks"]]
    if not any(b["benchmark"] == name for b in results["benchmarks"]):
        results["benchmarks"].append(fresh)
    results["reruns"] = [r for r in results.get("reruns", []) if r["benchmark"] != name]
    results["reruns"].append({"benchmark": name, "date": datetime.date.today().isoformat(), "why": why,
                              "command": command})
    results["summary"] = runner.summary_rows(results)
    return results


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.rerun", description=__doc__.splitlines()[0])
    parser.add_argument("benchmark", choices=sorted(RERUNNABLE))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--why", required=True, help="the change that made the rows stale (goes into the Markdown)")
    parser.add_argument("--json", dest="json_path", default="docs/benchmarks.json")
    parser.add_argument("--markdown", dest="markdown_path", default="docs/benchmarks.md")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    path = Path(args.json_path)
    if not path.is_file():
        print(f"{path}: no such file; run `rig bench --json {path}` first", file=sys.stderr)
        return 2
    results = json.loads(path.read_text())
    command = f"python -m bench.rerun {args.benchmark} --seed {args.seed}" + (" --quick" if args.quick else "")
    try:
        results = rerun(results, args.benchmark, args.seed, args.why, command, args.quick)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 2
    path.write_text(json.dumps(results, indent=2))
    # the full run's own command, its seed included (its drawn grids are the rows' conditions)
    full = ("rig bench" + (" --quick" if results["quick"] else "")
            + (f" --seed {results['seed']}" if "seed" in results else "") + f" --markdown {args.markdown_path}")
    Path(args.markdown_path).write_text(runner.markdown(results, full))
    Console().print(runner.summary_table(results))
    print(f"wrote {path} and {args.markdown_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
