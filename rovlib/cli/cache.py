"""``rovlib cache``: the result cache of finished flights: what it holds, or clear it."""

from __future__ import annotations

import argparse
import os

from rovlib.core.errors import RovlibError


def add_parser(commands) -> None:
    cache = commands.add_parser(
        "cache", help="the result cache of finished flights: what it holds, or clear it",
        description="Every flight a campaign flies is kept in the result cache, keyed by the "
                    "flight, every loop setting it flies with and the code version, so a rerun "
                    "flies only what changed. It lives in $ROVLIB_CACHE if set (off or 0: no "
                    "cache), else build/cache/ of the checkout, else ~/.cache/rovlib.")
    cache.add_argument("action", choices=("info", "clear"),
                       help="info: where it is, how many entries of this code and of other "
                            "code, their size; clear: remove the entries")
    cache.add_argument("--other-code", action="store_true",
                       help="with clear: only the entries of other code versions (never served "
                            "again)")
    cache.set_defaults(run=_run_cache)


def _run_cache(args: argparse.Namespace) -> int:
    from rovlib.studies import cache

    if args.other_code and args.action != "clear":
        raise RovlibError("--other-code goes with clear")
    code = cache.code_version()
    where = cache.folder()
    if where is None:
        print(f"the result cache is off ({cache.ENVIRONMENT}={os.environ[cache.ENVIRONMENT]})")
        return 0
    if args.action == "clear":
        removed = cache.clear(keep_code=code if args.other_code else None)
        kind = "of other code " if args.other_code else ""
        print(f"removed {removed} entries {kind}from {where}")
        return 0
    held = cache.info(code)
    size = held["bytes"]
    kinds = ", ".join(f"{n} {kind}" for kind, n in held["by_kind"].items())
    print(f"{where}: {held['entries']} entries ({kinds}), "
          f"{f'{size / 1e6:.1f} MB' if size >= 1e6 else f'{size / 1e3:.0f} kB'}; "
          f"{held['this_code']} of this code ({code}), "
          f"{held['entries'] - held['this_code']} of other code (never served; "
          f"rovlib cache clear --other-code removes them)")
    return 0

