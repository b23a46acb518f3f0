"""``<results>/index.html``: the results folder as a page to browse (written by ``regenerate``).

One section per executed notebook (its title, a link to the executed notebook), one figure per
saved figure: the PNG (linking to the PDF), its caption (the markdown cell the notebook shows it
under), the paper's figure it reproduces where there is one, and links to the tables behind it
(the tables the notebook saves in the cells that draw it, the study tables it is drawn from, and
the notebook's summary numbers). Only files that exist are linked, so every link resolves
(``tests/test_site.py`` opens the page in a headless browser and checks every image and link).
"""
from __future__ import annotations

import html
import json
import re
from pathlib import Path

from rfstudy.core import safeio
from rfstudy.study.notebooks import NOTEBOOKS

#: the paper's figures the study's figures reproduce (arXiv 2510.25464)
PAPER_FIGURES = {
    "rsse_over_blocks": "the paper's Fig. 2 (RSSE over blocks, Q = 9)",
    "rsse_vs_q": "the paper's Fig. 3 (average inference RSSE against Q)",
    "rsse_over_blocks_second": "the paper's Fig. 2 in the second regime (+100 dB with clutter)",
    "system_beampatterns": "the paper's Fig. 1 (the system: DFT-codebook beams)",
    "system_trajectories": "the paper's Fig. 1 and Table III (targets and their motion)",
}
#: study tables a figure is drawn from that the notebook does not name in the cell itself
DRAWN_FROM = {
    "rsse_over_blocks": ("closed_loop.parquet",), "gospa": ("closed_loop.parquet",),
    "rsse_vs_q": ("closed_loop.parquet", "inference_averages.csv", "inference_averages_assignment.csv"),
    "rsse_over_blocks_second": ("closed_loop_second.parquet", "inference_averages_second.csv"),
    "regimes_map": ("sensing_regimes.parquet", "sensing_regimes_summary.csv"),
    "regimes_detection": ("sensing_regimes_detection.csv", "sensing_regimes_targets.parquet"),
    "beyond_ablation": ("beyond_a.csv", "beyond_a_paired.csv"),
    "beyond_regimes": ("beyond_a.csv", "beyond_b.csv", "beyond_c.csv"),
}
_TABLE = re.compile(r"[\"']([A-Za-z0-9_]+\.(?:csv|parquet))[\"']")


def _text(cell) -> str:
    src = cell.get("source", "")
    return "".join(src) if isinstance(src, list) else str(src)


def _plain(text: str) -> str:
    return re.sub(r"[*`]", "", " ".join(text.split()))


def _sentence(markdown: str) -> str:
    """The first sentence of a markdown cell's first paragraph that is not a heading, plain."""
    paras = [p for p in markdown.strip().split("\n\n") if p.strip() and not p.lstrip().startswith("#")]
    if not paras:
        return ""
    first = _plain(paras[0])
    cut = re.search(r"(?<=[.!?])\s", first)
    first = first[: cut.start()] if cut else first
    return first if len(first) <= 240 else first[:237].rsplit(" ", 1)[0] + " ..."


def figures_of(executed: Path, stems) -> tuple[str, dict[str, dict]]:
    """``(title, {figure stem: {"caption", "tables"}})`` read from an executed notebook: a figure
    is drawn in the first code cell that names it; its caption is the section heading above that
    cell and the first sentence of the markdown cell right above it; its tables are those the
    cells since the previous figure save."""
    try:
        cells = json.loads(executed.read_text())["cells"]
    except (OSError, ValueError, KeyError, TypeError):     # not an executed notebook: nothing to show
        return "", {}
    title, heading, last_md, window, out = "", "", "", [], {}
    for cell in cells:
        text = _text(cell)
        if cell["cell_type"] == "markdown":
            heads = [ln.lstrip("#").strip() for ln in text.splitlines() if ln.startswith("#")]
            if heads:
                title = title or heads[0]
                heading = _plain(heads[-1])
            last_md = text
            continue
        window.extend(_TABLE.findall(text))
        for stem in stems:
            if stem not in out and re.search(rf"[\"']{re.escape(stem)}[\"']", text):
                sentence = _sentence(last_md)
                out[stem] = {"caption": heading + (f": {sentence}" if sentence and sentence != heading else ""),
                             "tables": list(dict.fromkeys(window))}
                window = []
        last_md = ""
    return title, out


def write_index(results: Path, params) -> Path:
    """Write ``<results>/index.html`` for the notebooks executed there; returns its path."""
    results = Path(results)
    tables = results / "tables"
    parts = []
    for nb in NOTEBOOKS:
        executed = results / "notebooks" / f"{nb.name}.ipynb"
        if not executed.is_file():
            continue
        title, found = figures_of(executed, nb.figures)
        summary = tables / f"{nb.name}.summary.json"
        head = (f'<section id="{nb.name}"><h2>{html.escape(title or nb.name)}</h2>'
                f'<p>Executed notebook: <a href="notebooks/{nb.name}.ipynb">{nb.name}.ipynb</a>'
                + (f' · summary numbers: <a href="tables/{summary.name}">{summary.name}</a>' if summary.is_file() else "")
                + "</p>")
        figs = []
        for stem in nb.figures:
            png, pdf = results / "figures" / f"{stem}.png", results / "figures" / f"{stem}.pdf"
            if not png.is_file():
                continue
            info = found.get(stem, {"caption": "", "tables": []})
            names = [t for t in dict.fromkeys(info["tables"] + list(DRAWN_FROM.get(stem, ()))) if (tables / t).is_file()]
            links = ", ".join(f'<a href="tables/{html.escape(t)}">{html.escape(t)}</a>' for t in names) or "none"
            paper = PAPER_FIGURES.get(stem, "beyond the paper" if nb.name.startswith(("06", "07")) else "supports the text")
            img = f'<img src="figures/{stem}.png" alt="{stem}" loading="lazy">'
            figs.append(f'<figure id="{stem}"><a href="figures/{stem}.pdf">{img}</a>' if pdf.is_file() else
                        f'<figure id="{stem}">{img}')
            figs[-1] += (f"<figcaption><b>{stem}</b> — {html.escape(info['caption'])}<br>"
                         f"<i>{html.escape(paper)}</i> · tables: {links}</figcaption></figure>")
        parts.append(head + "".join(figs) + "</section>")
    toc = "".join(f'<li><a href="#{nb.name}">{nb.name}</a></li>' for nb in NOTEBOOKS
                  if (results / "notebooks" / f"{nb.name}.ipynb").is_file())
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>rfstudy: {html.escape(params.profile)} results</title>
<style>body{{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}}
figure{{margin:1.5em 0}} img{{max-width:100%;border:1px solid #ddd}} figcaption{{font-size:0.9em;color:#333}}</style>
</head><body>
<h1>rfstudy · profile {html.escape(params.profile)}</h1>
<p>Parameter hash {html.escape(params.digest())}; every figure with the notebook that draws it, its caption
there, the paper's figure it reproduces and the tables behind it.</p>
<ul>{toc}</ul>
{''.join(parts)}
</body></html>
"""
    path = results / "index.html"
    safeio.atomic_write(path, lambda f: f.write(page), mode="w")
    return path
