"""The results page (docs/results.md): each benchmark script rewrites its own section of it.

A section is the text between the marker comments `<!-- results:NAME -->` and
`<!-- /results:NAME -->` (invisible in rendered Markdown); everything outside the markers is
written by hand and kept. Scripts call `write_section` with `--results docs/results.md`.
"""

from __future__ import annotations

import datetime
import os
from collections.abc import Sequence
from pathlib import Path

from planning.atomic import write_text_atomic


def markers(name: str) -> tuple[str, str]:
    """The begin and end marker comments of section `name`."""
    return f"<!-- results:{name} -->", f"<!-- /results:{name} -->"


def replace_section(page: str, name: str, body: str) -> str:
    """`page` with the text between section `name`'s markers replaced by `body`; a page without
    the section gets it appended. ValueError when only one marker is there, a marker is
    repeated, or the end comes before the begin."""
    begin, end = markers(name)
    counts = page.count(begin), page.count(end)
    if counts == (0, 0):
        return f"{page.rstrip()}\n\n{begin}\n{body.strip()}\n{end}\n".lstrip()
    if counts != (1, 1) or page.index(begin) > page.index(end):
        raise ValueError(f"results page: section {name!r} needs one {begin} followed by one "
                         f"{end} (found {counts[0]} and {counts[1]})")
    head, rest = page.split(begin)
    _, tail = rest.split(end)
    return f"{head}{begin}\n{body.strip()}\n{end}{tail}"


def write_section(path: str | os.PathLike, name: str, body: str) -> None:
    """Rewrite section `name` of the page at `path` (started when missing), atomically."""
    path = Path(path)
    page = path.read_text() if path.is_file() else ""
    write_text_atomic(path, replace_section(page, name, body))


def publish(text: str, path: str | os.PathLike | None, name: str) -> None:
    """Print a benchmark's `text` and, when a page `path` is given, rewrite its section
    `name` with it."""
    print(text)
    if path:
        write_section(path, name, text)


def machine() -> str:
    """This machine's CPU (model name of /proc/cpuinfo, where there is one) and core count."""
    model = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {os.cpu_count()} cores"


def provenance(command: Sequence[str]) -> str:
    """One line: the command that measured a section, on which machine, when (UTC)."""
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return f"`{' '.join(command)}` on {machine()}, {when}."


def table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)
