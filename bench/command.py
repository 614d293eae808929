"""`rig bench`: the benchmarks register their own subcommand (entry-point group `rig.commands`,
pyproject.toml), so that `rig` knows nothing of `bench` and the harness depends on the service,
never the other way round."""

from __future__ import annotations

import json
import time
from pathlib import Path


def register(sub) -> None:
    """Add `rig bench` to the `rig` command's subparsers."""
    from rig.cli import _common, _seed

    p = sub.add_parser("bench", help="every benchmark beside its baseline, as one table")
    _common(p)
    p.add_argument("--quick", action="store_true", help="a short version (about a minute)")
    p.add_argument("--json", dest="json_path", metavar="FILE", help="write the results as JSON")
    p.add_argument("--markdown", dest="markdown_path", metavar="FILE",
                   help="write the table and the machine as Markdown (docs/benchmarks.md)")
    p.add_argument("--seed", type=_seed, default=None,
                   help="the seed of the estimators' drawn step grid (default: drawn from the clock, printed)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rig.cli import console
    from rig.config import load_config

    from .runner import markdown, run_all

    config = load_config(args.config, args.overrides)
    seed = args.seed if args.seed is not None else int(time.time()) % 100000
    results = run_all(config, quick=args.quick, console=console, seed=seed)
    if args.json_path:
        Path(args.json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_path).write_text(json.dumps(results, indent=2))
        console.print(f"wrote {args.json_path}")
    if args.markdown_path:
        command = ("rig bench" + (" --quick" if args.quick else "") + f" --seed {seed}"
                   + f" --markdown {args.markdown_path}")
        Path(args.markdown_path).parent.mkdir(parents=True, exist_ok=True)
        Path(args.markdown_path).write_text(markdown(results, command))
        console.print(f"wrote {args.markdown_path}")
    return 0
