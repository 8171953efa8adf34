"""MkDocs hooks: the reports and figures of ``scripts/report/`` (written by the repository's scripts)
become part of the site as ``report/...``, so the pages show them without a copy under ``docs/``;
on the API reference, the docstrings' Sphinx roles become code and links."""

from __future__ import annotations

import re
from pathlib import Path

from mkdocs.structure.files import File

REPORT = Path(__file__).resolve().parents[1] / "scripts" / "report"


def on_files(files, config):
    for path in sorted(REPORT.iterdir()):
        if path.suffix in (".md", ".png"):
            files.append(File.generated(config, f"report/{path.name}", abs_src_path=str(path)))
    return files


# The docstrings name other objects with Sphinx's roles (:func:`~hover_twin.core.batch.run_batch`),
# which Markdown leaves as text: on the API reference each becomes code, linked where the page
# documents that object (mkdocstrings gives it its full name as id). ``~`` shows the last part only.
ROLE = re.compile(r":(?:func|class|mod|data|attr|meth|exc|obj):<code>(~?)([^<]+)</code>")


def on_page_content(html, page, config, files):
    if page.file.src_uri != "api.md":
        return html
    ids = set(re.findall(r'id="([\w.]+)"', html))

    def code(m: re.Match) -> str:
        target = m.group(2).lstrip(".")
        shown = target.rsplit(".", 1)[-1] if m.group(1) else m.group(2)
        text = f"<code>{shown}</code>"
        return f'<a href="#{target}">{text}</a>' if target in ids else text

    return ROLE.sub(code, html)
