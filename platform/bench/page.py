"""``mp3rl bench NAME|all [--write PAGE]``: run benchmarks, and with ``--write`` record their output in a page.

Without ``--write`` a benchmark runs as its own ``main(argv)``; ``all`` runs every benchmark but the tools
(:data:`TOOLS`), each with the same arguments, and exits 1 if any failed (after the rest ran).

With ``--write PAGE`` (``mp3rl bench all --write docs/benchmarks.md``) each benchmark's printed output is also
captured and written into PAGE as one section between ``<!-- bench: NAME -->`` and ``<!-- /bench: NAME -->``: the
command, the machine (CPU model, CPUs, OS), the date (UTC), the commit (with ``+dirty`` for uncommitted changes),
the 1-minute load average before and after, the exit status, the ``FIGURE`` lines as a table and the whole output.
Only the sections of the benchmarks that ran are replaced, so ``mp3rl bench envs --write docs/benchmarks.md``
refreshes one section; every text outside the sections (the page's notes) stays as it is. The header between
``<!-- bench: header -->`` and ``<!-- /bench: header -->`` names the machine, date and commit of the latest write.
Only what the benchmark prints through Python's ``sys.stdout`` is captured (not its subprocesses' own output).
"""

from __future__ import annotations

import datetime
import importlib
import io
import os
import platform as host
import re
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

#: commands of ``mp3rl bench`` that are tools rather than benchmarks: ``all`` leaves them out
TOOLS = ("paired", "peer")

_FIGURE = re.compile(r"^FIGURE (\S+) (\S+) (\S+)\s*$")
_HEADER_START, _HEADER_END = "<!-- bench: header -->", "<!-- /bench: header -->"
_SECTIONS_END = "<!-- bench: sections end -->"

_PAGE_TEMPLATE = f"""# Benchmarks

Written by `mp3rl bench all --write docs/benchmarks.md` (or `mp3rl bench NAME [ARGS] --write docs/benchmarks.md`
for one benchmark's section); every figure in a generated section (between its `<!-- bench: NAME -->` markers) is
that command's output on the machine, date and commit the section names. Speeds are ratios against a floor or a peer measured in the same run, so they are comparable across
machines; absolute times are not.

{_HEADER_START}
{_HEADER_END}

{_SECTIONS_END}
"""


class UsageError(ValueError):
    """A malformed ``--write`` argument (exit status 2)."""


def split_write(argv: Sequence[str]) -> tuple[list[str], Path | None]:
    """Take ``--write PAGE`` / ``--write=PAGE`` out of ``argv`` (only before a ``--``, after which the arguments
    belong to another command, as in ``mp3rl bench paired``). Returns the remaining arguments and PAGE or None."""
    rest: list[str] = []
    page: Path | None = None
    args = list(argv)
    i = 0
    while i < len(args):
        arg = args[i]
        if arg == "--":
            rest += args[i:]
            break
        if arg == "--write" or arg.startswith("--write="):
            value = arg.split("=", 1)[1] if "=" in arg else (args[i + 1] if i + 1 < len(args) else "")
            if not value or value.startswith("-"):
                raise UsageError("--write: needs the page's path, e.g. --write docs/benchmarks.md")
            page = Path(value)
            i += 1 if "=" in arg else 2
            continue
        rest.append(arg)
        i += 1
    return rest, page


@dataclass(frozen=True)
class Where:
    """The machine, date and commit one benchmark ran on (the section's provenance line)."""

    machine: str
    date: str
    commit: str

    @staticmethod
    def here() -> Where:
        from mp3rl.platform.provenance import cpu_model, git_state

        try:
            cpus = len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            cpus = os.cpu_count() or 1
        commit, _, dirty, _ = git_state()
        date = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        machine = f"{cpu_model()}, {cpus} CPUs, {host.system()} {host.machine()}"
        return Where(machine, date, commit[:12] + ("+dirty" if dirty == "true" else ""))


@dataclass(frozen=True)
class Outcome:
    """One benchmark's run: its command line, exit status, printed output, wall time (s), the load before/after."""

    name: str
    command: str
    code: int
    output: str
    wall_s: float
    load: tuple[float, float]


class _Tee(io.TextIOBase):
    """A text stream writing to ``stream`` and keeping a copy (the benchmark still prints as it runs)."""

    def __init__(self, stream: TextIO):
        self.stream, self.copy = stream, io.StringIO()

    def write(self, text: str) -> int:
        self.stream.write(text)
        self.copy.write(text)
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def _load() -> float:
    try:
        return float(os.getloadavg()[0])
    except OSError:  # pragma: no cover - no load average on this OS
        return float("nan")


def run_one(name: str, module: str, argv: list[str], capture: bool) -> Outcome:
    """Run benchmark ``name`` (``module.main(argv)``); its exit status is 0 when ``main`` returns None, the code of a
    ``SystemExit`` it raises (its argparse errors), 1 for any other exception (printed, not raised)."""
    tee = _Tee(sys.stdout) if capture else None
    load_before, start = _load(), time.perf_counter()
    try:
        if tee is None:
            code = importlib.import_module(module).main(argv)
        else:
            with redirect_stdout(tee):
                code = importlib.import_module(module).main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except Exception as exc:  # noqa: BLE001 - one failing benchmark must not stop `all`; its error is recorded
        print(f"mp3rl bench {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
        if tee is not None:
            tee.copy.write(f"\n{type(exc).__name__}: {exc}\n")
        code = 1
    command = " ".join(["mp3rl bench", name, *argv])
    output = tee.copy.getvalue() if tee is not None else ""
    return Outcome(name, command, int(code or 0), output, time.perf_counter() - start, (load_before, _load()))


def figures(output: str) -> list[tuple[str, str, str]]:
    """The ``FIGURE <name> <value> <unit>`` lines of a benchmark's output (:func:`mp3rl.platform.bench.figure`)."""
    matches = (_FIGURE.match(line) for line in output.splitlines())
    return [(m.group(1), m.group(2), m.group(3)) for m in matches if m]


def section(outcome: Outcome, where: Where, description: str) -> str:
    """The Markdown section of one benchmark's run, markers included."""
    status = "exit 0" if outcome.code == 0 else f"**exit {outcome.code}: failed**"
    lines = [
        f"<!-- bench: {outcome.name} -->",
        f"## {outcome.name}",
        "",
        description,
        "",
        f"`{outcome.command}` on {where.machine}, {where.date}, commit `{where.commit}`; 1-min load average "
        f"{outcome.load[0]:.1f} before, {outcome.load[1]:.1f} after; {outcome.wall_s:.0f} s, {status}.",
        "",
    ]
    rows = figures(outcome.output)
    if rows:
        lines += ["| figure | value | unit |", "| --- | --- | --- |"]
        lines += [f"| `{n}` | {v} | {u} |" for n, v, u in rows]
        lines.append("")
    lines += ["<details><summary>output</summary>", "", "```text", outcome.output.rstrip("\n"), "```", "</details>"]
    lines += [f"<!-- /bench: {outcome.name} -->", ""]
    return "\n".join(lines)


def update_page(path: Path, sections: Mapping[str, str], where: Where, names: Sequence[str]) -> None:
    """Write ``sections`` (name -> :func:`section` text) into the page at ``path`` (created from the template if
    missing): an existing section of the same name is replaced where it stands, a new one goes before the end
    marker; the header names ``where`` and the benchmarks just written. Everything else on the page stays."""
    text = path.read_text() if path.exists() else _PAGE_TEMPLATE
    if _HEADER_START not in text or _HEADER_END not in text:
        text = text.rstrip("\n") + f"\n\n{_HEADER_START}\n{_HEADER_END}\n"
    head, rest = text.split(_HEADER_START, 1)
    _, tail = rest.split(_HEADER_END, 1)
    header = f"Latest write: {', '.join(names)} on {where.machine}, {where.date}, commit `{where.commit}`."
    text = f"{head}{_HEADER_START}\n{header}\n{_HEADER_END}{tail}"
    for name, body in sections.items():
        start, end = f"<!-- bench: {name} -->", f"<!-- /bench: {name} -->"
        if start in text and end in text:
            before, after = text.split(start, 1)
            text = before + body.rstrip("\n") + after.split(end, 1)[1]
        elif _SECTIONS_END in text:
            text = text.replace(_SECTIONS_END, body + "\n" + _SECTIONS_END, 1)
        else:
            text = text.rstrip("\n") + "\n\n" + body
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def _description(module: str) -> str:
    doc = importlib.import_module(module).__doc__ or ""
    return " ".join(doc.strip().split("\n\n", 1)[0].split())


def run(
    name: str,
    argv: Sequence[str],
    benchmarks: Mapping[str, str],
    where: Callable[[], Where] | None = None,
) -> int:
    """``mp3rl bench NAME ARGS`` (``NAME`` a key of ``benchmarks``, module paths, or ``all``): the exit status."""
    try:
        rest, page = split_write(argv)
    except UsageError as err:
        print(f"mp3rl bench: {err}", file=sys.stderr)
        return 2
    if name != "all":
        if page is None:
            return int(importlib.import_module(benchmarks[name]).main(rest) or 0)
        if name in TOOLS:
            print(f"mp3rl bench {name}: --write: a tool's output is not a benchmark section", file=sys.stderr)
            return 2
    names = [n for n in benchmarks if n not in TOOLS] if name == "all" else [name]
    outcomes = []
    for each in names:
        if name == "all":
            print(f"== mp3rl bench {each} ==", flush=True)
        outcomes.append(run_one(each, benchmarks[each], rest, capture=page is not None))
    if page is not None:
        here = (where or Where.here)()
        sections = {o.name: section(o, here, _description(benchmarks[o.name])) for o in outcomes}
        update_page(page, sections, here, names)
        print(f"mp3rl bench: wrote {', '.join(names)} into {page}", flush=True)
    if name != "all":
        return outcomes[0].code
    failed = [f"{o.name} (exit {o.code})" for o in outcomes if o.code]
    if failed:
        print("mp3rl bench all: failed: " + ", ".join(failed), file=sys.stderr)
        return 1
    return 0
