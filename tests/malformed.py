"""Malformed variants of a good text file, as a careless user or a torn copy makes them: cut
short, emptied, garbage bytes, each line dropped, each line's first number corrupted or turned
into a string, and absurd values put in place of chosen numbers. The tests of every parser
(calibrations, recordings, run logs) sweep a real file through these.

Each variant is ``(label, bytes)``; the label says what was done, so a failing case names itself.
"""

from __future__ import annotations

import re

NUMBER = re.compile(r"(?<![\w.\"'])-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?(?![\w\"'])")


def variants(text: str, absurd: dict[str, str] | None = None) -> list[tuple[str, bytes]]:
    """Every malformed variant of ``text``. ``absurd`` maps a label to a regular-expression
    substitution ``"pattern=>replacement"`` applied wherever it matches (e.g. an image width
    of 99,999,999)."""
    lines = text.splitlines(keepends=True)
    data = text.encode()
    out = [("emptied", b""), ("blank lines only", b"\n\n\n"),
           ("garbage bytes", b"\x00\xff\xfe" + data[3:]),
           ("last byte cut", data[:-1].rstrip(b"\n")[:-1])]
    for share in (0.25, 0.5, 0.75):
        out.append((f"cut at {share:.0%}", data[:int(len(data) * share)]))
    for index, line in enumerate(lines):
        if line.strip():
            out.append((f"line {index + 1} dropped", "".join(lines[:index] + lines[index + 1:])
                        .encode()))
        match = NUMBER.search(line)
        if match:
            for label, token in (("corrupted", "x" + match.group()[1:]),
                                 ("turned to a string", f'"{match.group()}"')):
                changed = line[:match.start()] + token + line[match.end():]
                out.append((f"line {index + 1}'s first number {label}",
                            "".join(lines[:index] + [changed] + lines[index + 1:]).encode()))
    for label, rule in (absurd or {}).items():
        pattern, replacement = rule.split("=>")
        changed, count = re.subn(pattern, replacement, text, flags=re.MULTILINE)
        assert count, f"{label}: {pattern!r} is not in the file"
        out.append((label, changed.encode()))
    return out
