"""What ``gcs regress`` writes: JUnit XML for CI, and a report folder people read.

Input: one :class:`FlightResult` per scenario file, in file order.  JUnit XML (the schema
Jenkins, GitLab and GitHub test reporters read): one ``testsuite`` of one ``testcase``
per file, with a ``failure`` naming each failed expectation (``key: measured vs limit``)
or an ``error`` when the flight could not be flown.  The report folder: one PNG per flight
(written by the workers), ``index.md`` and ``index.html`` (a table of verdicts, then each
flight's verdicts and figure) and ``results.json`` (every summary, for scripts).
"""

from __future__ import annotations

import html
import json
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class FlightResult:
    """One scenario file's outcome (picklable: it comes back from a worker process)."""

    index: int
    file: str
    stem: str
    name: str = ""
    passed: bool | None = None
    """None: not flown (``error`` says why)."""
    verdicts: list[dict[str, Any]] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)
    plot: str | None = None
    tlog: str | None = None
    error: str | None = None
    wall_s: float = 0.0
    stack_pid: int | None = None
    """The simulator process that flew it (one per persistent stack; None in process)."""

    @property
    def status(self) -> str:
        """``pass``, ``FAIL`` or ``ERROR``."""
        return "ERROR" if self.passed is None else "pass" if self.passed else "FAIL"

    @property
    def failures(self) -> list[str]:
        """The text of each failed verdict."""
        return [v["text"] for v in self.verdicts if not v["passed"]]

    def line(self) -> str:
        """One line for the terminal."""
        head = f"{self.status:5} {self.stem}"
        if self.passed is None:
            return f"{head}: {self.error}"
        if not self.passed:
            return f"{head}: " + "; ".join(self.failures)
        settle = self.summary.get("settle_time_euler_s")
        return head + (f" (settled at {settle:.3f} s)" if settle is not None else "")


def junit_xml(results: Sequence[FlightResult], *, suite: str = "gcs regress",
              total_s: float = 0.0) -> ET.ElementTree:
    """The JUnit XML document of ``results``."""
    failures = sum(r.passed is False for r in results)
    errors = sum(r.passed is None for r in results)
    root = ET.Element("testsuites", name=suite, tests=str(len(results)),
                      failures=str(failures), errors=str(errors), time=f"{total_s:.3f}")
    ts = ET.SubElement(root, "testsuite", name=suite, tests=str(len(results)),
                       failures=str(failures), errors=str(errors), skipped="0",
                       time=f"{sum(r.wall_s for r in results):.3f}")
    for r in results:
        case = ET.SubElement(ts, "testcase", classname=Path(r.file).parent.name or "scenarios",
                             name=r.stem, file=r.file, time=f"{r.wall_s:.3f}")
        out = [v["text"] for v in r.verdicts]
        out += [f"{what}: {path}" for what, path in (("plot", r.plot), ("tlog", r.tlog)) if path]
        if r.passed is None:
            err = ET.SubElement(case, "error", message=r.error or "not flown", type="FlightError")
            err.text = r.error
        elif not r.passed:
            fail = ET.SubElement(case, "failure", message="; ".join(r.failures),
                                 type="expectation")
            fail.text = "\n".join(out)
        if out:
            ET.SubElement(case, "system-out").text = "\n".join(out)
    ET.indent(root)
    return ET.ElementTree(root)


def write_junit(path: str | Path, results: Sequence[FlightResult], total_s: float) -> Path:
    """Write the JUnit XML file (parents created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    junit_xml(results, total_s=total_s).write(path, encoding="utf-8", xml_declaration=True)
    return path


def _figure(value: Any, unit: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}{unit}"
    return f"{value}{unit}"


def _row(r: FlightResult) -> list[str]:
    s = r.summary
    return [r.stem, r.name or "-", r.status, _figure(s.get("settle_time_euler_s"), " s"),
            _figure(s.get("final_error_deg"), " deg"),
            "; ".join(r.failures) if r.passed is False else (r.error or "")]


_HEAD = ["file", "scenario", "result", "settle (Euler)", "final error", "failed"]


def index_markdown(results: Sequence[FlightResult], title: str) -> str:
    """``index.md``: the table, then each flight's verdicts and figure."""
    lines = [f"# {title}", "", "| " + " | ".join(_HEAD) + " |",
             "|" + " --- |" * len(_HEAD)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in _row(r)) + " |" for r in results]
    for r in results:
        lines += ["", f"## {r.stem}: {r.status}", "", f"`{r.file}`", ""]
        lines += [f"- {v['text']}" for v in r.verdicts] or ["- (no expectations)"]
        if r.error:
            lines.append(f"- error: {r.error}")
        if r.plot:
            lines += ["", f"![{r.stem}]({Path(r.plot).name})"]
    return "\n".join(lines) + "\n"


def index_html(results: Sequence[FlightResult], title: str) -> str:
    """``index.html``: the same as :func:`index_markdown`, for a browser."""
    esc = html.escape
    colour = {"pass": "#2a2", "FAIL": "#c22", "ERROR": "#c80"}
    rows = "".join(
        "<tr>" + "".join(f"<td>{esc(c)}</td>" for c in cells[:2])
        + f'<td style="color:{colour[r.status]}"><b>{r.status}</b></td>'
        + "".join(f"<td>{esc(c)}</td>" for c in cells[3:]) + "</tr>\n"
        for r, cells in ((r, _row(r)) for r in results))
    parts = [f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{esc(title)}"
             "</title><style>body{font-family:sans-serif} td,th{padding:2px 8px;"
             "border-bottom:1px solid #ddd}</style></head><body>",
             f"<h1>{esc(title)}</h1><table><tr>"
             + "".join(f"<th>{esc(h)}</th>" for h in _HEAD) + f"</tr>\n{rows}</table>"]
    for r in results:
        items = "".join(f"<li>{esc(v['text'])}</li>" for v in r.verdicts)
        if r.error:
            items += f"<li>error: {esc(r.error)}</li>"
        parts.append(f'<h2 id="{esc(r.stem)}">{esc(r.stem)}: {r.status}</h2>'
                     f"<p><code>{esc(r.file)}</code></p><ul>{items}</ul>")
        if r.plot:
            parts.append(f'<img src="{esc(Path(r.plot).name)}" alt="{esc(r.stem)}" '
                         'style="max-width:100%">')
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_report(directory: str | Path, results: Sequence[FlightResult], *,
                 title: str = "gcs regress") -> Path:
    """Write ``index.md``, ``index.html`` and ``results.json`` (the PNGs are there already)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "index.md").write_text(index_markdown(results, title), encoding="utf-8")
    (directory / "index.html").write_text(index_html(results, title), encoding="utf-8")
    (directory / "results.json").write_text(
        json.dumps([asdict(r) for r in results], indent=1) + "\n", encoding="utf-8")
    return directory
