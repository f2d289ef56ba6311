"""The report's blocks rendered as Markdown and HTML.

Writes report.md, report.html, report.json, and the tables alone to docs/RESULTS.md.
"""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wipmpc.dynamics.static_loads import arm_static_loads
from wipmpc.experiments.files import markdown_cell
from wipmpc.experiments.report.content import page_blocks
from wipmpc.experiments.report.entry import Entry
from wipmpc.summary import jsonable

if TYPE_CHECKING:
    from wipmpc.experiments.horizon import HorizonStudy


def render_markdown(blocks: list[tuple[str, Any]], root: Path) -> str:
    """Markdown, figures referenced by relative path (missing files are left out)."""
    out: list[str] = []
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            out += ["#" * int(kind[1]) + " " + value, ""]
        elif kind == "p":
            out += [value, ""]
        elif kind == "table":
            header, rows = value
            out.append("| " + " | ".join(markdown_cell(h) for h in header) + " |")
            out.append("|" + "|".join("---" for _ in header) + "|")
            out += ["| " + " | ".join(markdown_cell(c) for c in row) + " |" for row in rows]
            out.append("")
        elif kind == "img":
            path, alt = value
            if (root / path).is_file():
                out += [f"![{alt}]({path})", ""]
        elif kind == "video" and (root / value).is_file():
            out += [f"Animation: [{value}]({value})", ""]
    return "\n".join(out)


def _inline_md(text: str) -> str:
    """Escapes text for HTML and renders `code` and **bold**."""
    parts = html.escape(text).split("`")
    for i in range(1, len(parts), 2):
        parts[i] = f"<code>{parts[i]}</code>"
    joined = "".join(parts)
    bold = joined.split("**")
    for i in range(1, len(bold), 2):
        bold[i] = f"<strong>{bold[i]}</strong>"
    return "".join(bold)


_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1250px; color: #222; line-height: 1.4; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; text-align: right; }
th { background: #eee; } td:first-child, td:nth-child(2) { text-align: left; white-space: nowrap; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.3em 0; }
figure { margin: 0.5em 0 1.2em 0; } figcaption { font-size: 0.85em; color: #555; }
code { background: #f3f3f3; padding: 0 0.2em; }
h2 { border-bottom: 1px solid #ccc; padding-bottom: 0.2em; margin-top: 1.8em; }
"""


def render_html(blocks: list[tuple[str, Any]], root: Path, title: str = "wipmpc results") -> str:
    """A self-contained HTML page: figures embedded as data URIs, videos linked (relative)."""
    body: list[str] = []
    for kind, value in blocks:
        if kind in ("h1", "h2", "h3"):
            body.append(f"<{kind}>{_inline_md(value)}</{kind}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(value)}</p>")
        elif kind == "table":
            header, rows = value
            body.append("<table><thead><tr>" + "".join(f"<th>{_inline_md(h)}</th>" for h in header) + "</tr></thead>")
            body.append("<tbody>")
            body += ["<tr>" + "".join(f"<td>{_inline_md(c)}</td>" for c in row) + "</tr>" for row in rows]
            body.append("</tbody></table>")
        elif kind == "img":
            path, alt = value
            file = root / path
            if file.is_file():
                data = base64.b64encode(file.read_bytes()).decode("ascii")
                body.append(
                    f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'
                    f"<figcaption>{html.escape(alt)} ({html.escape(path)})</figcaption></figure>"
                )
        elif kind == "video" and (root / value).is_file():
            src = html.escape(value)
            body.append(
                f'<p><video controls preload="metadata" width="960" src="{src}"></video><br>'
                f'Animation: <a href="{src}">{src}</a></p>'
            )
    return (
        f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{html.escape(title)}</title>\n'
        f"<style>{_CSS}</style>\n</head>\n<body>\n" + "\n".join(body) + "\n</body>\n</html>\n"
    )


def write_report(
    entries: Sequence[Entry], out: Path, command: str, wall_s: float | None = None, studies: Sequence[HorizonStudy] = ()
) -> list[Path]:
    """Writes report.md, report.html and report.json into ``out``."""
    out = Path(out)
    blocks = page_blocks(entries, command, wall_s, studies=studies, static_loads=arm_static_loads())
    md, page, js = out / "report.md", out / "report.html", out / "report.json"
    md.write_text(render_markdown(blocks, out))
    page.write_text(render_html(blocks, out))
    data = {
        "command": command,
        "runs": [
            {
                "scenario": e.name,
                "folder": e.folder,
                "criterion": e.criterion,
                "met": e.met,
                "summary": e.summary,
            }
            for e in entries
        ],
    }
    js.write_text(json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n")
    return [md, page, js]


def write_results_md(entries: Sequence[Entry], path: Path, command: str, studies: Sequence[HorizonStudy] = ()) -> Path:
    """The report's tables (no figures), with the command that regenerates them."""
    blocks: list[tuple[str, Any]] = [
        ("h1", "Results"),
        (
            "p",
            f"Generated by `{command}` (simulated on the reduced-model plant, δ = 0.02 s). The full report "
            "with every figure is report.html / report.md in the --out folder. Step times depend on the "
            "machine and its load.",
        ),
    ]
    if studies:
        from wipmpc.experiments.horizon import DEFAULT_HORIZONS, DEFAULT_PITCH_WEIGHT

        def cmd(st: HorizonStudy) -> str:
            opts = "" if st.horizons == DEFAULT_HORIZONS else f" --horizons {','.join(map(str, st.horizons))}"
            if st.pitch_weight != DEFAULT_PITCH_WEIGHT:
                opts += f" --pitch-weight {st.pitch_weight:g}"
            return f"`wipmpc study horizon {st.scenario}{opts}`"

        names = ", ".join(cmd(st) for st in studies)
        blocks.append(("p", f"The horizon study files (horizon.json) come from {names} (default --out)."))
    blocks.append(("p", "What the numbers mean, and what they do not show: docs/SCENARIOS.md, section Findings."))
    blocks += page_blocks(entries, command, None, figures=False, studies=studies, static_loads=arm_static_loads())[2:]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_markdown(blocks, path.parent))
    return path
