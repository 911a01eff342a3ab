"""The result cache: every finished flight, found again by everything that determines it.

A flight's result (its measured values, ``rovlib.studies.campaigns.FLIGHT_COLUMNS``, and for seed 0 its
log) is stored under the SHA-256 of its *description*: the flight (scenario, speed, column, seed,
duration), the fully resolved ``rovlib.live.loop_settings.LoopSettings`` it flies with (the column's method and
pipeline configuration, the seed, the controller preset and its gains, the condition, the loop's
rate, ... every field), the code version (``code_version``, a hash of the package's parsed code,
its comments and docstrings aside) and, for a column flown by an external peer, the peer's own
version. So a result is served again only to a flight that would fly exactly as it did, by the same
code; a changed parameter or a changed line of code misses, and is flown anew (docs/design.md,
§ Campaigns).

Where it lives: ``ROVLIB_CACHE`` if set (a folder; ``off`` or ``0`` turns the cache off), else
``build/cache/`` of the source checkout rovlib runs from, else ``~/.cache/rovlib`` (or
``$XDG_CACHE_HOME/rovlib``). One ``.npz`` per flight under ``flights/``, written through a temporary
file and renamed into place, so a killed run leaves no torn entry; an entry that cannot be read
(torn, corrupt, of another format) is a miss, never an error. ``rovlib cache info`` says what is
there, ``rovlib cache clear`` empties it (``--other-code``: only the entries of other code
versions).

Beside the campaigns' flights, two more kinds, under the same rules (the code version and the
numeric libraries' versions in every key): ``runs/``, single closed-loop runs (``run``: a
``rovlib.live.loop.run`` of a scenario that says how it was made, ``Scenario.recipe``; the notebooks'
step responses, rate studies and condition flights), and ``results/``, the JSON results of a
study (``remember``: an operating-envelope cell, a detector comparison). A study's timings
(CPU per frame, detection times) are then those of the run that measured them, all methods of
a cell side by side in that one run; ``ROVLIB_CACHE=off`` measures everything anew.
"""

from __future__ import annotations

import ast
import hashlib
import json
import math
import os
import platform
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rovlib.live import loop, loop_settings
from rovlib.core.errors import RovlibError

FORMAT = 1  # of an entry; part of every description, so a new format misses the old entries
ENVIRONMENT = "ROVLIB_CACHE"
OFF = ("off", "0", "none", "false", "no")
TOP = Path(__file__).resolve().parents[2]
KIND = "flights"  # a campaign's flights (``load``, ``store``)
RUNS = "runs"  # single closed-loop runs (``run``)
RESULTS = "results"  # a study's JSON results (``remember``)
KINDS = (KIND, RUNS, RESULTS)


def folder() -> Path | None:
    """The cache's folder (``ROVLIB_CACHE``, else the checkout's ``build/cache``, else the user's
    cache folder), or None when the cache is off. Not created until something is stored."""
    configured = os.environ.get(ENVIRONMENT, "").strip()
    if configured.lower() in OFF:
        return None
    if configured:
        chosen = Path(configured).expanduser()
        if chosen.exists() and not chosen.is_dir():
            raise RovlibError(f"{ENVIRONMENT}={configured}: that is a file, not a folder for the "
                              f"result cache (off or 0 turns the cache off)")
        return chosen
    if (TOP / "pyproject.toml").is_file() and (TOP / "rovlib").is_dir():
        return TOP / "build" / "cache"
    home = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(home) / "rovlib"


def canonical(description: dict) -> str:
    """``description`` as canonical JSON: sorted keys, exact floats (``repr``), tuples as lists.
    Anything JSON cannot say exactly (an object, NaN) is a TypeError, never a lossy key."""
    return json.dumps(description, sort_keys=True, separators=(",", ":"), allow_nan=False,
                      default=_plain)


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot key the result cache on a {type(value).__name__}: {value!r}")


def digest(description: dict) -> str:
    """The SHA-256 of the canonical ``description``: the entry's name."""
    return hashlib.sha256(canonical({**description, "format": FORMAT}).encode()).hexdigest()


@dataclass(frozen=True)
class Entry:
    """A cached flight: its measured values (``FLIGHT_COLUMNS`` past the flight's identity) and,
    for seed 0, its log."""

    values: dict
    log: loop.Log | None


def path_of(description: dict, root: Path | None = None, kind: str = KIND) -> Path | None:
    root = folder() if root is None else root
    return None if root is None else root / kind / f"{digest(description)}.npz"


def load(description: dict, root: Path | None = None) -> Entry | None:
    """The entry stored for ``description``, or None: none stored, the cache off, or an entry
    that is torn, corrupt or not exactly this description (a miss, never an error)."""
    arrays = _matching(description, KIND, root)
    if arrays is None or "values" not in arrays:
        return None
    try:
        values = json.loads(str(arrays["values"]))
    except ValueError:
        return None
    if not isinstance(values, dict):
        return None
    log = log_from(arrays) if "summary" in arrays else None
    if "summary" in arrays and log is None:
        return None
    return Entry({k: math.nan if v is None else v for k, v in values.items()}, log)


def store(description: dict, values: dict, log: loop.Log | None = None,
          root: Path | None = None) -> Path | None:
    """Keep ``values`` (and ``log``) under ``description``; nothing when the cache is off."""
    path = path_of(description, root)
    if path is None:
        return None
    arrays = {"description": np.array(canonical({**description, "format": FORMAT})),
              "values": np.array(json.dumps({k: None if isinstance(v, float) and math.isnan(v)
                                             else v for k, v in values.items()}, default=_plain))}
    if log is not None:
        arrays.update(log_arrays(log))
    write_npz(path, arrays)
    return path


def log_arrays(log: loop.Log) -> dict:
    """A run log as arrays for an ``.npz``: one per column, and its summary as JSON."""
    columns = {k: np.asarray(log[k], str if k == "status" else float) for k in log.columns}
    return {"summary": np.array(json.dumps(log.summary)), **columns}


def log_from(arrays: dict) -> loop.Log | None:
    """The run log in ``arrays`` (``log_arrays``), or None if its columns are not the loop's."""
    columns = {k: arrays[k].tolist() for k in loop.LOG_COLUMNS if k in arrays}
    if set(columns) != set(loop.LOG_COLUMNS) or "summary" not in arrays:
        return None
    try:
        summary = json.loads(str(arrays["summary"]))
    except ValueError:
        return None
    return loop.Log(columns=columns, summary=summary)


def write_npz(path: Path, arrays: dict) -> None:
    """``arrays`` to ``path`` (compressed) through a temporary file in the same folder, renamed
    into place: a reader sees the old file or the whole new one, never a torn one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".", suffix=".partial.npz")
    os.close(handle)
    try:
        np.savez_compressed(temporary, **arrays)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def read_npz(path: Path) -> dict | None:
    """Every array of the ``.npz`` at ``path``, or None if it cannot be read whole; a file that
    is there but cannot be read (torn, corrupt) is also a warning naming it, since it will be
    computed again, and that takes time someone may wonder about."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as error:
        if Path(path).is_file():
            warnings.warn(f"result cache entry {path} cannot be read ({type(error).__name__}: "
                          f"{error}): not trusted, computed again", CorruptEntryWarning,
                          stacklevel=2)
        return None


class CorruptEntryWarning(RuntimeWarning):
    """A result-cache entry that is there but cannot be read: it is a miss (``read_npz``)."""


def entries(root: Path | None = None, kinds=KINDS) -> list[Path]:
    """Every entry's file (of ``kinds``: by default all three)."""
    root = folder() if root is None else root
    return [] if root is None else sorted(p for kind in kinds for p in (root / kind).glob("*.npz"))


def code_version(package: Path | None = None) -> str:
    """The version of the package's code (or of the package folder ``package``): 16 hex digits
    of a SHA-256 over every module of the package, each as its path and the hash of its parsed
    code (``sources_hash``, ``code_digest``). A cached flight
    is reused, and a published result is fresh (``rovlib.studies.results_check``), only when the
    code that made it is the code that runs now.

    Parsed code, not bytes: a comment, a docstring, a blank line or a reformatted expression is
    no change of what runs, so it keeps every cached flight and every published row fresh; any
    change of a name, a constant, an operator, a statement or an import is a change.

    The module's path (relative to the package, ``/``-separated) is part of the hash. Imports
    are code and hashed anyway, so a moved module usually changes its importers too; but not
    always: a module's relative imports (``from . import x``) mean other modules after a move
    with the same text, and two modules whose contents are swapped would otherwise hash alike.
    A move with nothing else changed then flies again what the cache holds, the safe side of
    a key that must never serve a result of other code (docs/design.md, § Campaigns).

    What it cannot see: the hash is of the syntax tree of this Python's ``ast`` (rovlib pins
    3.11; another version's grammar dumps its trees otherwise, so the same source there is
    another version), and a program that prints its own ``__doc__`` (the ``--help`` of
    ``python -m rovlib.studies.figures_check``) shows the docstring it has; no number rests on
    one."""
    root = Path(__file__).parents[1] if package is None else Path(package)  # every stage
    return sources_hash(root, sorted(root.rglob("*.py")))


def peer_version() -> str:
    """A hash of the ORB-SLAM3 peer's own sources and pins (``peers/orbslam3/``: its server, its
    vocabulary builder, its ``requirements.lock``), which ``code_version`` does not cover: part
    of a peer column's cache key. Its ``.py`` files count by their parsed code, as the
    package's do; its lock by its bytes (every pinned version is part of it). Empty where the
    checkout has no peer folder."""
    from rovlib.methods import orbslam3

    folder = orbslam3.PEER_DIR
    if not folder.is_dir():
        return ""
    return sources_hash(folder, sorted(p for p in folder.rglob("*")
                                       if p.is_file() and p.suffix in (".py", ".lock")))


def sources_hash(root: Path, paths) -> str:
    """16 hex digits of a SHA-256 over ``paths`` in the order given: each file's path relative
    to ``root`` (``/``-separated) and the SHA-256 of its content, a ``.py`` file's parsed code
    (``code_digest``), any other file's bytes."""
    digest = hashlib.sha256()
    for path in paths:
        source = Path(path).read_bytes()
        digest.update(Path(path).relative_to(root).as_posix().encode() + b"\0")
        digest.update(code_digest(source) if Path(path).suffix == ".py"
                      else hashlib.sha256(source).digest())
    return digest.hexdigest()[:16]


_CODE_DIGESTS: dict[bytes, bytes] = {}  # SHA-256 of a source's bytes -> its code_digest


def code_digest(source: bytes) -> bytes:
    """The SHA-256 of the code in the Python ``source``: its syntax tree (``ast.parse``) without
    the docstrings of the module, its classes and functions, written out by ``ast.dump``
    without line and column numbers. So comments, docstrings, blank lines and layout do not
    change it, and any change of what runs does. A source that does not parse counts by its
    bytes (it still changes the version whenever it is edited). Remembered per content for the
    process: parsing the whole package takes most of a second, and every cached run asks."""
    key = hashlib.sha256(source).digest()
    if key not in _CODE_DIGESTS:
        try:
            tree = ast.parse(source)
        except (SyntaxError, ValueError):  # ValueError: a null byte in the source
            text = b"unparsed\0" + source
        else:
            text = ast.dump(_without_docstrings(tree), annotate_fields=True,
                            include_attributes=False).encode()
        _CODE_DIGESTS[key] = hashlib.sha256(text).digest()
    return _CODE_DIGESTS[key]


def _without_docstrings(tree: ast.AST) -> ast.AST:
    """``tree`` with the docstring taken out of every module, class and function: a string
    constant as the first statement of its body, the rule of ``ast.get_docstring``."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) \
                and node.body and isinstance(node.body[0], ast.Expr) \
                and isinstance(node.body[0].value, ast.Constant) \
                and isinstance(node.body[0].value.value, str):
            node.body = node.body[1:]
    return tree


# the libraries a flight's numbers rest on (rendering, vision, filters, the fuzzy surface)
NUMERIC_LIBRARIES = ("numpy", "scipy", "opencv-contrib-python-headless", "scikit-fuzzy",
                     "filterpy")


def environment_version() -> dict:
    """Python's version and those of ``NUMERIC_LIBRARIES`` ("" for one not installed): part of
    every cache key, since the same code on another OpenCV or NumPy may fly otherwise."""
    from importlib import metadata

    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return ""

    return {"python": platform.python_version(), **{n: version(n) for n in NUMERIC_LIBRARIES}}


def versions(peer: bool = False) -> dict:
    """What every key of ``run`` and ``remember`` holds beside the caller's description: the code
    version and the numeric libraries' (``code_version``, ``environment_version``) and, with
    ``peer``, the ORB-SLAM3 peer's (``peer_version``)."""
    out = {"code": code_version(), "environment": environment_version()}
    if peer:
        out["peer"] = peer_version()
    return out


def remember(description: dict, compute: Callable[[], object], peer: bool = False):
    """``compute()``'s result (JSON-able: dicts, lists, numbers, strings; NaN kept), computed once
    per ``description`` and code (``versions``) and read back afterwards. Returned as JSON gives
    it back (tuples as lists) whether computed now or read, so a caller sees one kind of value."""
    key = {"result": description, **versions(peer)}
    arrays = _matching(key, RESULTS)
    if arrays is not None and "result" in arrays:
        try:
            return json.loads(str(arrays["result"]))
        except ValueError:
            pass  # torn: a miss
    text = json.dumps(compute(), default=_plain)
    _keep(key, RESULTS, {"result": np.array(text)})
    return json.loads(text)


def run(scenario, duration: float | None = None,
        settings: loop_settings.LoopSettings = loop_settings.LoopSettings()) -> loop.Log:
    """``rovlib.live.loop.run(scenario, duration, settings)``, flown once per scenario recipe
    (``Scenario.recipe``), duration, every field of ``settings`` and code (``versions``; with the
    peer's for a peer method), and read back afterwards. A scenario without a recipe (made by
    hand) is flown every time."""
    recipe = getattr(scenario, "recipe", None)
    if recipe is None:
        return loop.run(scenario, duration, settings)
    settings = settings.check()
    key = {"run": {"scenario": recipe, "duration_s": None if duration is None else float(duration),
                   "settings": asdict(settings)},
           **versions(peer=settings.method in loop_settings.PEER_METHODS)}
    arrays = _matching(key, RUNS)
    log = None if arrays is None else log_from(arrays)
    if log is None:
        log = loop.run(scenario, duration, settings)
        _keep(key, RUNS, log_arrays(log))
    return log


def _matching(key: dict, kind: str, root: Path | None = None) -> dict | None:
    """The arrays of the entry stored under ``key``, or None: none, the cache off, or an entry
    that cannot be read or is not exactly this key."""
    path = path_of(key, root, kind)
    arrays = None if path is None or not path.is_file() else read_npz(path)
    if arrays is None or "description" not in arrays or \
            str(arrays["description"]) != canonical({**key, "format": FORMAT}):
        return None
    return arrays


def _keep(key: dict, kind: str, arrays: dict) -> None:
    """``arrays`` stored under ``key`` (nothing when the cache is off)."""
    path = path_of(key, kind=kind)
    if path is not None:
        write_npz(path, {"description": np.array(canonical({**key, "format": FORMAT})), **arrays})


def info(code: str | None = None, root: Path | None = None) -> dict:
    """What the cache holds: its folder (None when off), entries, bytes, and how many entries
    are of code version ``code`` (the rest are of other code: never served, ``clear`` them)."""
    root = folder() if root is None else root
    paths = entries(root)
    kinds = {kind: sum(p.parent.name == kind for p in paths) for kind in KINDS}
    counts = {}
    for path in paths:
        version = _code_of(path)
        counts[version] = counts.get(version, 0) + 1
    return {"folder": root, "entries": len(paths), "bytes": sum(p.stat().st_size for p in paths),
            "this_code": counts.get(code, 0) if code else None, "by_code": counts,
            "by_kind": kinds}


def clear(keep_code: str | None = None, root: Path | None = None) -> int:
    """Remove every entry (with ``keep_code``: those of every other code version, and unreadable
    ones); return how many were removed."""
    removed = 0
    for path in entries(root):
        if keep_code is None or _code_of(path) != keep_code:
            path.unlink(missing_ok=True)
            removed += 1
    return removed


def _code_of(path: Path) -> str | None:
    """The code version an entry was flown by (None if it cannot be read)."""
    try:
        with np.load(path, allow_pickle=False) as data:
            return json.loads(str(data["description"])).get("code")
    except (OSError, ValueError, EOFError, KeyError, AttributeError, zipfile.BadZipFile):
        return None
