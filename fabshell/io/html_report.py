"""``report/index.html``: the report as one self-contained page, with a 3D view.

The page is ``report/summary.md`` in HTML (its headings, paragraphs, lists,
tables and pictures; the pictures inlined as data URIs) under an interactive
3D view of ``report/assembly.glb`` (:mod:`fabshell.io.gltf`) coloured by mold,
with a legend of the molds; click an element to see its id and mold.  The
GLB and the viewer (``fabshell/viewer/fabshell-viewer.js``: three.js bundled,
built by ``fabshell/viewer/build.sh``) are inlined too, so the page opens from
disk, or from an e-mail, with no network: browsers refuse ``file://`` pages
the module imports and file fetches a viewer would otherwise need.

The page reports what happened in the element ``#viewer-status`` ("3D view:
N elements" once drawn) and counts script errors in ``body[data-errors]``,
which the tests read in headless Chromium.
"""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path

from ..core.colours import cluster_colours

VIEWER_JS = Path(__file__).resolve().parents[1] / "viewer" / "fabshell-viewer.js"

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 0 auto; max-width: 1100px; padding: 0 16px;
       color: #222; line-height: 1.45; }
h1 { font-size: 1.6em; } h2 { margin-top: 1.6em; border-bottom: 1px solid #ddd; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 2px 8px; vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; }
code { background: #f3f3f3; padding: 0 3px; }
img { max-width: 100%; }
#view { width: 100%; height: 540px; border: 1px solid #ccc; position: relative; }
#legend { font-size: 0.85em; margin: 4px 0; }
#legend span.sw { display: inline-block; width: 0.9em; height: 0.9em; margin: 0 3px 0 10px;
                  vertical-align: -0.1em; border: 1px solid #888; }
"""


def _inline(text: str) -> str:
    """Markdown's inline code, bold and links, on escaped text."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for p in parts:
        if p.startswith("`") and p.endswith("`") and len(p) > 1:
            out.append(f"<code>{html.escape(p[1:-1])}</code>")
            continue
        p = html.escape(p, quote=False)
        p = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", p)
        p = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', p)
        out.append(p)
    return "".join(out)


def markdown_html(md: str, images: dict[str, str] | None = None) -> str:
    """The HTML of fabshell's own markdown (``summary.md``): ``#`` headings,
    paragraphs, ``-`` lists, ``|`` tables (``---:`` columns right-aligned) and
    ``![alt](file)`` pictures, ``images`` mapping a file to its ``src`` (a data
    URI).  Not a general markdown converter: the summary is written by
    :mod:`fabshell.io.report`, and this reads what that writes."""
    images = images or {}
    out: list[str] = []
    lines = md.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        if m := re.match(r"(#{1,4}) (.*)", line):
            n = len(m.group(1))
            out.append(f"<h{n}>{_inline(m.group(2))}</h{n}>")
            i += 1
        elif m := re.match(r"!\[([^\]]*)\]\(([^)]+)\)\s*$", line):
            src = images.get(m.group(2), m.group(2))
            out.append(f'<p><img alt="{html.escape(m.group(1))}" src="{src}"></p>')
            i += 1
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            right = [c.endswith(":") for c in rows[1]] if len(rows) > 1 else []
            body = rows[2:] if len(rows) > 1 else []
            out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in rows[0]) + "</tr>")
            for r in body:
                cells = "".join(
                    f"<td{' class=num' if j < len(right) and right[j] else ''}>{_inline(c)}</td>"
                    for j, c in enumerate(r)
                )
                out.append(f"<tr>{cells}</tr>")
            out.append("</table>")
        elif line.startswith("- "):
            out.append("<ul>")
            while i < len(lines) and lines[i].startswith("- "):
                item = lines[i][2:]
                i += 1
                while i < len(lines) and lines[i].startswith("  ") and lines[i].strip():
                    item += " " + lines[i].strip()
                    i += 1
                out.append(f"<li>{_inline(item)}</li>")
            out.append("</ul>")
        else:
            para = [line]
            i += 1
            while i < len(lines) and lines[i].strip() and not re.match(r"[#|!-]", lines[i][:1]):
                para.append(lines[i])
                i += 1
            out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def write_index_html(report_dir: Path, manifest: dict, glb: Path, summary_md: str) -> Path:
    """``index.html`` in ``report_dir`` from ``summary_md`` (its pictures read from
    ``report_dir``) and the GLB file ``glb``; returns its path."""
    images = {p.name: _data_uri(p, "image/png") for p in sorted(Path(report_dir).glob("*.png"))}
    colours = cluster_colours(len(manifest["clusters"]))
    legend = "".join(
        f'<span class="sw" style="background: rgb({", ".join(str(round(255 * v)) for v in rgb)})">'
        f"</span>{html.escape(c['id'])}&nbsp;&times;&nbsp;{c['count']}"
        for c, rgb in zip(manifest["clusters"], colours, strict=True)
    )
    # the title and the outcome first, then the 3D view, then the rest
    cut = summary_md.find("\n## ")
    head, rest = (summary_md, "") if cut < 0 else (summary_md[:cut], summary_md[cut:])
    glb64 = base64.b64encode(Path(glb).read_bytes()).decode("ascii")
    viewer = VIEWER_JS.read_text(encoding="utf-8")
    title = html.escape(
        f"fabshell {manifest['case']}: {manifest['k']} molds for {manifest['N']} elements"
    )
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title>
<style>{_STYLE}</style>
<script>
window.fabshellErrors = [];
window.addEventListener("error", function (e) {{
  window.fabshellErrors.push(String(e.message || (e.target && (e.target.src || e.target.href))));
  document.body.dataset.errors = window.fabshellErrors.length;
}}, true);
var consoleError = console.error;
console.error = function () {{
  window.fabshellErrors.push(Array.prototype.join.call(arguments, " "));
  document.body.dataset.errors = window.fabshellErrors.length;
  consoleError.apply(console, arguments);
}};
window.addEventListener("unhandledrejection", function (e) {{
  window.fabshellErrors.push(String(e.reason));
  document.body.dataset.errors = window.fabshellErrors.length;
}});
</script>
</head>
<body data-errors="0">
{markdown_html(head, images)}
<h2>3D view</h2>
<p id="viewer-status">3D view: loading (it needs JavaScript and WebGL)</p>
<div id="view"></div>
<p id="legend">Drag to turn, scroll to zoom, right-drag to pan; click an element:
<strong id="picked">-</strong><br>{legend}</p>
{markdown_html(rest, images)}
<script id="glb" type="application/octet-stream">{glb64}</script>
<script>{viewer}</script>
<script>
window.fabshellViewer.show(
  document.getElementById("view"),
  document.getElementById("glb").textContent.trim(),
  document.getElementById("viewer-status"),
  document.getElementById("picked")
).catch(function (err) {{ console.error(err); }});
</script>
</body>
</html>
"""
    path = Path(report_dir) / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
