"""The ``rovlib`` command. Each subcommand is a thin shell over one rovlib function, in a module
of its own (``rovlib.cli.odometry`` for ``rovlib odometry``); this package's ``main`` builds the
parser from them and runs the command given (``rovlib`` and ``python -m rovlib`` call it).

A user's mistake (bad argument, impossible configuration) prints one line, ``rovlib: error: ...``,
and exits with status 2; only a bug in rovlib shows a traceback.

A standard output closed by its reader (``rovlib odometry ... | head -1``) ends the command
quietly with status 141, the status a shell reports for any Unix tool stopped by SIGPIPE
(``seq 1000000 | head -1``): no traceback, and a pipeline under ``set -o pipefail`` learns that
the output was not all delivered, as it would from ``cat`` or ``seq``. Output files are written
(aside and renamed) before the summary lines are printed, so they are complete either way.

Ctrl-C (SIGINT) and SIGTERM end a command as cleanly: every ``finally`` runs (a vehicle gets
neutral sticks and is disarmed, cameras and peers are closed, the run log is closed after its
last whole loop, a file being written aside is removed), then one line, ``rovlib: interrupted``
or ``rovlib: terminated``, and the shell's status for that signal, 130 or 143.

May import: anything of rovlib.
"""

from __future__ import annotations

import argparse
import os
import sys

from rovlib.cli import (bench, cache, calibrate, detectors, experiment, geometry, identify,
                        live, odometry, simulate)
from rovlib.core.errors import RovlibError


PIPE_CLOSED = 128 + 13  # 128 + SIGPIPE: what the shell shows for a tool killed by a closed pipe
INTERRUPTED = 128 + 2  # 128 + SIGINT
TERMINATED = 128 + 15  # 128 + SIGTERM


class Terminated(BaseException):
    """SIGTERM, raised where the main thread is, so that it unwinds as Ctrl-C does (a
    BaseException: no ``except Exception`` on the way takes it for an error of its own)."""


def _terminate(signum, frame):
    raise Terminated


def main(argv: list[str] | None = None) -> int:
    import signal
    import threading

    previous = None
    if threading.current_thread() is threading.main_thread():  # signals reach the main one
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = _main(argv)
        sys.stdout.flush()  # through a pipe the last lines are buffered: a closed one fails here
        return code
    except BrokenPipeError:
        # The Python docs' recipe (library/signal, "Note on SIGPIPE"): point the descriptor at
        # /dev/null, so that the interpreter's own flush at exit does not fail a second time.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return PIPE_CLOSED
    except KeyboardInterrupt:
        print("rovlib: interrupted", file=sys.stderr)
        return INTERRUPTED
    except Terminated:
        print("rovlib: terminated", file=sys.stderr)
        return TERMINATED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(argv: list[str] | None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "run"):
        parser.print_help()
        return 2
    try:
        return args.run(args)
    except RovlibError as error:
        print(f"rovlib: error: {error}", file=sys.stderr)
        return 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error: ``rovlib COMMAND: error: ...`` and exit status 2 (the
    usage is one ``--help`` away; subcommands' parsers are of this class too)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="rovlib",
        description="Stereo vision for vision-based control of inspection-class ROVs "
                    "(Hożyń & Żak 2021).")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")
    # one module a subcommand, in the order of --help and docs/cli.md
    for command in (geometry, calibrate, detectors, simulate, odometry, experiment, cache, live,
                    bench, identify):
        command.add_parser(commands)
    return parser
