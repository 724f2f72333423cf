"""The benchmarks' report: each script writes its own section of `benchmarks/README.md`,
between `<!-- NAME: written by benchmarks/SCRIPT -->` and `<!-- /NAME -->`, and the figures of
its run to `benchmarks/results/NAME.json`.

A section states the run (command line, quick or full, date, wall time), the machine (CPU
model, cores, JAX backend), the load average before and after, the package versions and the
tables. The README is replaced atomically (a temporary file, then `os.replace`), under a lock
on the folder, so that two scripts finishing at once keep both sections.
"""

import contextlib
import datetime
import json
import os
import pathlib
import platform
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

import jax

import xrayjax
from xrayjax.data import write_text

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parent
README = HERE / "README.md"
RESULTS = HERE / "results"

INTRODUCTION = """# Benchmarks

Each script in this folder times xrayjax against baselines measured in the same run and
writes its own section below (and the figures as JSON to `benchmarks/results/`). Run them
from the repository root, one at a time, e.g. `python benchmarks/geometry.py` (`--small` for a
quick run; `--no-write` to print the section without writing it).

Every figure that compares is a ratio against a baseline measured in the same run, on the
same machine and under the same load: the ratios are meaningful on a busy machine, the
absolute times less so. Each section records the machine, the load average before and after
its run and the package versions; the history of the figures is in git.
"""

_NAME = re.compile(r"[a-z][a-z0-9-]*")


def _begin(name: str) -> re.Pattern:
    return re.compile(rf"^<!-- {re.escape(name)}: written by [^\n]*-->[ \t]*$", re.M)


def _end(name: str) -> re.Pattern:
    return re.compile(rf"^<!-- /{re.escape(name)} -->[ \t]*$", re.M)


def _check_name(name: str) -> None:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ValueError(
            f"name: expected lower-case letters, digits and '-', starting with a letter, "
            f"got {name!r}"
        )


def cpu_model(cpuinfo: str | None = None) -> str:
    """The CPU's model name: the `model name` line of `/proc/cpuinfo` (or of the text
    `cpuinfo`), else `platform.processor()`, else the machine type."""
    if cpuinfo is None:
        try:
            cpuinfo = pathlib.Path("/proc/cpuinfo").read_text(errors="replace")
        except OSError:
            cpuinfo = ""
    for key in ("model name", "Model", "Hardware", "Processor"):
        m = re.search(rf"^{key}\s*:\s*(\S[^\n]*?)\s*$", cpuinfo, re.M)
        if m:
            return m.group(1)
    return platform.processor() or platform.machine() or "unknown CPU"


def machine() -> dict[str, Any]:
    """The machine of a run: CPU model, number of cores, JAX backend and device."""
    device = jax.devices()[0]
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "jax_backend": jax.default_backend(),
        "jax_device": getattr(device, "device_kind", str(device)),
    }


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages (`os.getloadavg`), or `None` where unknown."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def command_line(argv: Sequence[str] | None = None) -> str:
    """`python SCRIPT ARGS` of this run, the script relative to the repository root."""
    argv = list(sys.argv if argv is None else argv)
    script = pathlib.Path(argv[0]) if argv else pathlib.Path("?")
    try:
        script = script.resolve().relative_to(ROOT)
    except ValueError:
        script = pathlib.Path(script.name)
    return shlex.join(["python", script.as_posix(), *argv[1:]])


def source() -> str | None:
    """The git commit of the repository (short), with a mark when the package's files differ
    from it; `None` outside a git checkout."""
    try:
        run = lambda *a: subprocess.run(  # noqa: E731
            ["git", *a], cwd=ROOT, capture_output=True, text=True, timeout=30, check=True
        ).stdout.strip()
        commit = run("rev-parse", "--short", "HEAD")
        changed = run("status", "--porcelain", "--", "xrayjax")
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + (" (xrayjax/ with uncommitted changes)" if changed else "")


def _cell(value: Any) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table of `rows` (each as long as `columns`; `|` in a cell is escaped)."""
    if not columns:
        raise ValueError("columns: expected at least one column")
    for i, row in enumerate(rows):
        if len(row) != len(columns):
            raise ValueError(
                f"rows[{i}]: expected {len(columns)} cells (one per column), got {len(row)}"
            )
    lines = ["| " + " | ".join(_cell(c) for c in columns) + " |"]
    lines.append("|" + "---|" * len(columns))
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def replace_section(document: str, name: str, script: str, body: str) -> str:
    """`document` with the section `name` (between its markers) replaced by `body`, or with
    the section added at its end when it has none. The markers are
    `<!-- NAME: written by SCRIPT -->` and `<!-- /NAME -->`, each on its own line."""
    _check_name(name)
    begin, end = _begin(name), _end(name)
    if begin.search(body) or end.search(body):
        raise ValueError(f"body: must not hold the markers of section {name!r}")
    section = f"<!-- {name}: written by {script} -->\n{body.strip()}\n<!-- /{name} -->"
    starts, ends = list(begin.finditer(document)), list(end.finditer(document))
    if not starts and not ends:
        return document.rstrip("\n") + "\n\n" + section + "\n"
    if len(starts) != 1 or len(ends) != 1 or ends[0].start() < starts[0].end():
        raise ValueError(
            f"document: expected one '<!-- {name}: written by ... -->' line followed by one "
            f"'<!-- /{name} -->' line, found {len(starts)} and {len(ends)}"
        )
    return document[: starts[0].start()] + section + document[ends[0].end() :]


@contextlib.contextmanager
def _locked(folder: pathlib.Path) -> Iterator[None]:
    """An exclusive lock on `folder` (POSIX `flock`; no lock elsewhere)."""
    try:
        import fcntl
    except ImportError:  # not POSIX
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def _versions(extra: Sequence[str]) -> dict[str, str | None]:
    from importlib.metadata import PackageNotFoundError, version

    out = xrayjax.package_versions()
    for name in extra:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def _load_text(load: list[float] | None) -> str:
    return "unknown" if load is None else " / ".join(f"{v:.2f}" for v in load)


def _json_ready(value: Any) -> Any:
    """`value` with NumPy scalars and arrays, tuples and paths made JSON types."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_ready(v) for v in value]
    if isinstance(value, pathlib.PurePath):
        return value.as_posix()
    if hasattr(value, "tolist"):  # NumPy / JAX scalars and arrays
        return _json_ready(value.tolist())
    if isinstance(value, float) and value != value:
        return None
    return value


def add_arguments(parser) -> None:
    """The report's command-line option (`--no-write`)."""
    parser.add_argument(
        "--no-write",
        action="store_true",
        help="print the section only (benchmarks/README.md and benchmarks/results/ unchanged)",
    )


class Report:
    """One script's section of the benchmarks' README and its JSON record.

    **Arguments:**

    - `name`: the section's name (its markers and `results/NAME.json`).
    - `title`: the section's heading.
    - `description`: what is measured and against which baseline (Markdown).
    - `small`: a quick run (`--small`) rather than the full one.
    - `extra_packages`: packages whose versions are recorded besides
      `xrayjax.package_versions()`.
    - `argv`: the command line (default `sys.argv`).

    The load average and the time are taken when the report is made (before the run) and
    when it is written (after).
    """

    def __init__(
        self,
        name: str,
        title: str,
        description: str,
        small: bool,
        extra_packages: Sequence[str] = (),
        argv: Sequence[str] | None = None,
    ):
        _check_name(name)
        self.name = name
        self.title = title
        self.description = description.strip()
        self.small = bool(small)
        self.command = command_line(argv)
        self.script = shlex.split(self.command)[1]
        self.versions = _versions(extra_packages)
        self.source = source()
        self.date = datetime.datetime.now(datetime.UTC)
        self.load_before = load_average()
        self._t0 = time.perf_counter()
        self.settings: dict[str, Any] = {}
        self.tables: list[dict[str, Any]] = []
        self.notes: list[str] = []
        self.figures: dict[str, Any] = {}

    def table(
        self, title: str | None, columns: Sequence[str], rows: Sequence[Sequence[Any]]
    ) -> str:
        """Add a table (cells as shown); returns its Markdown."""
        text = markdown_table(columns, rows)
        self.tables.append(
            {"title": title, "columns": list(columns), "rows": [list(map(str, r)) for r in rows]}
        )
        print(("" if title is None else f"\n{title}\n") + "\n" + text, flush=True)
        return text

    def note(self, text: str) -> None:
        """Add a paragraph after the tables."""
        self.notes.append(text.strip())
        print("\n" + text.strip(), flush=True)

    def section(self, load_after: list[float] | None, wall_s: float) -> str:
        """The section's Markdown (without its markers)."""
        run = "quick run (`--small`)" if self.small else "full run"
        m = machine()
        versions = ", ".join(
            f"{k} {'not installed' if v is None else v}" for k, v in self.versions.items()
        )
        lines = [
            f"## {self.title}",
            "",
            self.description,
            "",
            f"- Run: `{self.command}`, {run}, {self.date:%Y-%m-%d %H:%M} UTC, {wall_s:.0f} s",
            f"- Machine: {m['cpu']}, {m['cores']} cores; JAX {m['jax_backend']} backend"
            + ("" if m["jax_device"] == m["jax_backend"] else f" ({m['jax_device']})"),
            f"- Load average (1 / 5 / 15 min): {_load_text(self.load_before)} before, "
            f"{_load_text(load_after)} after",
            f"- Packages: {versions}",
        ]
        if self.source is not None:
            lines.append(f"- Source: commit {self.source}")
        for key, value in self.settings.items():
            lines.append(f"- {key}: {value}")
        lines.append(f"- Figures: `benchmarks/results/{self.name}.json`")
        for table in self.tables:
            lines.append("")
            if table["title"]:
                lines += [table["title"], ""]
            lines.append(markdown_table(table["columns"], table["rows"]))
        for note in self.notes:
            lines += ["", note]
        return "\n".join(lines)

    def record(self, load_after: list[float] | None, wall_s: float) -> dict[str, Any]:
        """The JSON record of the run."""
        return _json_ready(
            {
                "name": self.name,
                "title": self.title,
                "script": self.script,
                "command": self.command,
                "run": "small" if self.small else "full",
                "date": self.date.isoformat(timespec="seconds"),
                "wall_s": round(wall_s, 3),
                "machine": machine(),
                "load_average": {"before": self.load_before, "after": load_after},
                "package_versions": self.versions,
                "source": self.source,
                "settings": self.settings,
                "tables": self.tables,
                "notes": self.notes,
                "figures": self.figures,
            }
        )

    def write(
        self,
        write: bool = True,
        readme: str | os.PathLike = README,
        results: str | os.PathLike = RESULTS,
    ) -> str:
        """Finish the run: its section replaces the old one in `readme` and its record goes
        to `results/NAME.json` (both atomically); with `write=False` the section is only
        printed. Returns the section's Markdown."""
        load_after = load_average()
        wall_s = time.perf_counter() - self._t0
        body = self.section(load_after, wall_s)
        if not write:
            print("\n" + body)
            return body
        readme, results = pathlib.Path(readme), pathlib.Path(results)
        results.mkdir(parents=True, exist_ok=True)
        record = json.dumps(self.record(load_after, wall_s), indent=2, allow_nan=False) + "\n"
        write_text(results / f"{self.name}.json", record)
        with _locked(readme.parent):
            document = readme.read_text(encoding="utf-8") if readme.is_file() else INTRODUCTION
            write_text(readme, replace_section(document, self.name, self.script, body))
        print(f"\nwritten: the section {self.name!r} of {readme.name}, {self.name}.json")
        return body
