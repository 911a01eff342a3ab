"""The code version a result file carries, written in the form ``make check-results`` reads.

``rovlib.studies.results_check`` calls a published result fresh when it carries the code version
of now (``rovlib.studies.cache.code_version``), by the file's kind: a ``"code"`` at the top of a
JSON document, a ``code`` column of a CSV, a ``"code"`` in each JSON Lines row, a ``code version
`X``` named in a Markdown page (docs/reproducing.md, "Is a published result fresh?"). The
producers of ``results/`` stamp their files through this module, so that the one form is written
where the one reader reads it.

A result computed from rows that each carry their version (the flights of a campaign, the
records of ``benchmarks/hull_transfer.py``) carries theirs, not the code's that summed them up
(``shared``): a table is as fresh as the flights it averages.
"""

from __future__ import annotations

from rovlib.studies import cache

KEY = "code"


def version() -> str:
    """The code version of this checkout (``cache.code_version``)."""
    return cache.code_version()


def shared(versions) -> str:
    """The one code version ``versions`` (an iterable of strings) share; when they are several,
    or none, every distinct one joined by ``+``, which is no version: ``results_check`` then
    reads the row as unstamped rather than as fresh (a mean over flights of two codes is of
    neither)."""
    distinct = sorted({str(v).strip() for v in versions if str(v).strip()})
    return distinct[0] if len(distinct) == 1 else "+".join(distinct)


def stamp(document: dict, code: str | None = None) -> dict:
    """``document`` with ``"code"`` first, at its top (``code``, by default this code's)."""
    return {KEY: version() if code is None else code,
            **{k: v for k, v in document.items() if k != KEY}}


def unstamp(document: dict) -> dict:
    """``document`` without its stamp: what a reader iterating its entries wants (a study's
    JSON is one entry per cell; its stamp is none)."""
    return {k: v for k, v in document.items() if k != KEY}


def markdown(code: str | None = None) -> str:
    """The sentence a Markdown page names its code version with (``code version `X```)."""
    return (f"Made by code version `{version() if code is None else code}` "
            f"(`rovlib.studies.cache.code_version`).")
