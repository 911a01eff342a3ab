"""The command line every benchmark script shares: a user's mistake ends in one line
(``peer.py: error: argument --frames: '0' is not a whole number from 1 (see peer.py --help)``,
exit status 2), found before any work is timed, as the ``rovlib`` command does (``rovlib.cli``);
only a bug shows a traceback.

A script takes it by name (Python puts a script's own folder first on its path):

    import benchmark_cli as cli

    parser = cli.parser(__doc__)
    parser.add_argument("--frames", type=cli.count, default=60)
    parser.add_argument("--json", type=cli.output_file)
    ...
    if __name__ == "__main__":
        sys.exit(cli.run(main))

The argument types check what the work would otherwise fail on minutes later: a folder that is not
there for the file the results go to, a seed numpy refuses, a count of nothing. What a script
writes it writes whole or not at all (``write_atomic``, ``write_json``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from pathlib import Path

from rovlib.core import config
from rovlib.core.errors import RovlibError


class _Parser(argparse.ArgumentParser):
    """argparse with one line for an error, as ``rovlib``'s own parser (the usage is one
    ``--help`` away)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parser(doc: str) -> argparse.ArgumentParser:
    """The script's parser, described by the first line of its docstring."""
    return _Parser(description=doc.splitlines()[0])


def count(text: str) -> int:
    """A whole number from 1: frames, repeats, loops, rounds, jobs."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number from 1")
    return value


def seed(text: str) -> int:
    """A random seed, a whole number from 0 (numpy's generators refuse a negative one, deep
    inside a flight)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a seed (a whole number from 0)")
    return value


def seeds(text: str) -> list[int]:
    """Comma-separated seeds, at least one."""
    values = [seed(part.strip()) for part in text.split(",") if part.strip()]
    if not values:
        raise argparse.ArgumentTypeError(f"{text!r} names no seed")
    return values


def positive(text: str) -> float:
    """A finite number above 0: a duration, a rate, a time step."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number above 0")
    return value


def records_file(text: str) -> Path:
    """A JSON Lines file the script appends each record to as it is made (resumable): not a
    folder; its folder is made if it is not there."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder, not a file to write")
    return path


def output_file(text: str) -> Path:
    """A file the results are written to: not a folder, and its folder must be there, checked
    before the work whose results it keeps."""
    path = records_file(text)
    if not path.resolve().parent.is_dir():
        raise argparse.ArgumentTypeError(f"folder {path.parent} for {path.name} does not exist")
    return path


def folder(text: str) -> Path:
    """A folder to read from, which must be there."""
    path = Path(text)
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"folder {text} does not exist")
    return path


def check_window(parser: argparse.ArgumentParser, scenario, start_s: float | None,
                 frames: int, rate: float = config.FRAME_RATE_HZ) -> None:
    """``--start`` and ``--frames`` must be a window of the flight ``scenario`` (a
    ``rovlib.control.missions.Scenario``): a window past its end would be flown on for as long
    as it asks, hours for a mistyped start. ``start_s`` None is the script's default start."""
    if start_s is None:
        return
    end = start_s + frames / rate
    if not 0 <= start_s <= end <= scenario.duration_s:  # a NaN is in no window
        parser.error(f"--start {start_s:g} s and {frames} frames (to {end:g} s) are not within "
                     f"the {scenario.duration_s:g} s of {scenario.name}")


def write_atomic(path, text: str) -> None:
    """``text`` to ``path`` through a temporary file beside it, renamed over it: a write that
    fails or is stopped leaves the old file whole and nothing beside it."""
    path = Path(path)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.",
                                         suffix=".partial")
    try:
        with os.fdopen(handle, "w") as file:
            file.write(text)
        os.chmod(temporary, 0o644)  # mkstemp's 0600 would keep the results from the others
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def write_json(data, path, indent: int = 2) -> None:
    """``data`` as indented JSON to ``path`` (nothing when ``path`` is None), whole or not at
    all: serialised before the file is touched."""
    if path:
        write_atomic(path, json.dumps(data, indent=indent))


def run(main) -> int:
    """``main()``'s exit status. Input the package refuses (a ``RovlibError``: a configuration
    it cannot fly, a file it cannot read) is printed as one line with status 2, and Ctrl-C as
    one line with the shell's 130, as ``rovlib`` does."""
    name = Path(sys.argv[0]).name
    try:
        return main()
    except RovlibError as error:
        print(f"{name}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted", file=sys.stderr)
        return 130
