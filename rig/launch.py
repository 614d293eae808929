"""The `rig` console script: what has to happen before the command line's own imports.

`rig.cli` imports numpy, numba and the project (about 0.5 s). Two things cannot wait for that:
- the fork server of `rig run` and of a local `rig campaign` starts first, so that its preload
  (the kernels, 1.3-1.8 s) runs beside those imports on the second core instead of after them;
- a Ctrl-C while they import ends the command with "interrupted" and status 130, not a traceback.
Only the command's first word (and a campaign's `--executor`) is read here; argparse reads the
rest, and `cmd_run` / `cmd_campaign` start the server themselves where this did not (a no-op where it did).
"""

from __future__ import annotations

import sys

SESSIONS, CAMPAIGNS = "sessions", "campaigns"


def preload_for(argv: list[str]) -> str | None:
    """Whose fork server the command will start (SESSIONS, CAMPAIGNS) or None, from its words."""
    if not argv or any(a in ("-h", "--help") for a in argv):
        return None
    if argv[0] == "run":
        return SESSIONS
    if argv[0] == "campaign" and _executor(argv[1:]) == "local":
        return CAMPAIGNS
    return None


def _executor(args: list[str]) -> str:
    """The value of `--executor` (its default: local) as argparse will read it."""
    value = "local"
    for i, a in enumerate(args):
        if a == "--executor" and i + 1 < len(args):
            value = args[i + 1]
        elif a.startswith("--executor="):
            value = a.partition("=")[2]
    return value


def main() -> int:
    argv = sys.argv[1:]
    try:
        which = preload_for(argv)
        if which is not None:
            from . import fork_server

            fork_server.prestart(fork_server.FOR_SESSIONS if which == SESSIONS else fork_server.FOR_CAMPAIGNS)
        from .cli import main as cli_main
    except KeyboardInterrupt:
        print(f"rig{' ' + argv[0] if argv else ''}: interrupted", file=sys.stderr)
        return 130
    return cli_main(argv)
