"""The HTML report: one self-contained page (inline CSS, SVG and script, no URL outside it)
with the take's summary numbers, the timeline, what the solve left out, and the per-marker
table sortable by clicking its column headers.

``summary`` holds the report JSON's take-level keys (process.write_outputs or the sidebar's
Report button): markers_present_percent, mean_confidence, marker_residual_mm, flip_frames,
filled_samples, outlier_samples, outlier_markers, take_swaps, warnings,
unlabelled_trajectories; a key left out (no solve) shows as "not solved".
"""

from html import escape

from .atomic_files import atomic_open
from .quality_report import PART_TITLES, TakeQuality
from .timeline_svg import timeline_svg

CSS = """
body{font:14px/1.4 system-ui,sans-serif;color:#1e1e1e;background:#f4f4f4;margin:0;padding:16px 24px}
h1{font-size:22px;margin:0 0 4px}h2{font-size:17px;margin:24px 0 8px}
section{background:#fff;border:1px solid #ddd;border-radius:6px;padding:8px 16px 12px;margin:12px 0}
.sub{color:#666;margin:0}.scroll{overflow-x:auto}
dl.numbers{display:grid;grid-template-columns:repeat(auto-fill,minmax(190px,1fr));gap:8px;margin:0}
dl.numbers div{background:#f7f7f7;border-radius:4px;padding:6px 10px}
dt{color:#666;font-size:12px}dd{margin:0;font-size:18px;font-weight:600}
ul{margin:4px 0 8px}table{border-collapse:collapse;font-variant-numeric:tabular-nums}
th,td{padding:3px 10px;border-bottom:1px solid #e6e6e6;text-align:right}
th:first-child,td:first-child,th:nth-child(2),td:nth-child(2){text-align:left}
th{cursor:pointer;user-select:none;background:#f7f7f7;position:sticky;top:0}
th[aria-sort=ascending]::after{content:" \\25B2"}th[aria-sort=descending]::after{content:" \\25BC"}
tr.worst td:first-child{color:#fff;background:#961919;font-weight:600}
td.zero{color:#aaa}.note{color:#666;font-size:12px}svg{max-width:100%;height:auto}
ul.chips{list-style:none;padding:0;display:flex;flex-wrap:wrap;gap:6px}
ul.chips li{background:#f2f2f2;border-radius:4px;padding:2px 8px}
"""

# First click on a number column sorts it largest first, on a text column A-Z; the next reverses.
SCRIPT = """
function sortTable(table, col) {
  const th = table.tHead.rows[0].cells[col];
  const numeric = th.dataset.type === 'number';
  const current = th.getAttribute('aria-sort');
  const ascending = current ? current === 'descending' : !numeric;
  for (const h of table.tHead.rows[0].cells) h.removeAttribute('aria-sort');
  th.setAttribute('aria-sort', ascending ? 'ascending' : 'descending');
  const body = table.tBodies[0];
  const key = r => numeric ? parseFloat(r.cells[col].dataset.value) : r.cells[col].textContent;
  const rows = Array.from(body.rows);
  rows.sort((a, b) => {
    const x = key(a), y = key(b);
    const d = numeric ? x - y : x.localeCompare(y);
    return ascending ? d : -d;
  });
  for (const r of rows) body.appendChild(r);
}
for (const table of document.querySelectorAll('table.sortable')) {
  Array.from(table.tHead.rows[0].cells).forEach((th, col) => th.addEventListener('click', () => sortTable(table, col)));
}
"""

COLUMNS = (  # (header, key in the quality rows, shown as)
    ("Measured %", "measured_percent", "{:.2f}"),
    ("Filled %", "filled_percent", "{:.2f}"),
    ("Unsure %", "unsure_percent", "{:.2f}"),
    ("Missing %", "missing_percent", "{:.2f}"),
    ("Longest gap (frames)", "longest_gap_frames", "{:d}"),
)


def shown(value, unit="", missing="not solved") -> str:
    if value is None:
        return missing
    return f"{value:g}{unit}" if isinstance(value, float) else f"{value}{unit}"


def _swap_line(s: dict) -> str:
    """One take-level check's change (a TakeSwap as a dict), in words."""
    if s.get("kind") == "filled":
        return f"{s['a']}: {s.get('frames', 0)} unlabelled samples given the label no point carried ({s['votes']} partners)"
    if s.get("kind") == "absent":
        return f"{s['b']}'s points given to {s['a']}, which no point carried (fit gained {s['agreement']:.2f})"
    if s.get("kind") == "contested":
        return (f"{s['a']}: {s.get('frames', 0)} unlabelled samples that move with its segment given the label, "
                f"its holder there unlabelled ({100 * s['agreement']:.0f} % of the spread removed)")
    if s.get("kind") == "segment":
        return (f"{s['a']} and {s['b']} swapped: each moved with the other's segment (distances "
                f"{100 * s['agreement']:.0f} % steadier exchanged)")
    return f"{s['a']} and {s['b']} swapped (agreement {s['agreement']:.2f}, {s['votes']} votes)"


def summary_section(q: TakeQuality, summary: dict) -> str:
    seconds = q.n_frames / q.frame_rate if q.frame_rate > 0 else 0.0
    items = [
        ("Frames", f"{q.n_frames}"), ("Frame rate", f"{q.frame_rate:g} Hz"), ("Duration", f"{seconds:.2f} s"),
        ("Markers present", shown(summary.get("markers_present_percent"), " %", "-")),
        ("Mean confidence", shown(summary.get("mean_confidence"), "", "-")),
        ("Marker residual", shown(summary.get("marker_residual_mm"), " mm")),
        ("Flip frames", shown(summary.get("flip_frames"))),
        ("Filled samples", shown(summary.get("filled_samples"))),
        ("Outlier samples", shown(summary.get("outlier_samples"))),
        ("Take swaps", f"{len(summary.get('take_swaps') or [])}"),
        ("Warnings", f"{len(summary.get('warnings') or [])}"),
    ]
    cards = "".join(f"<div><dt>{escape(k)}</dt><dd>{escape(v)}</dd></div>" for k, v in items)
    lists = ""
    swaps = summary.get("take_swaps") or []
    if swaps:
        lists += "<h3>Take-level checks (labels swapped back, moved or filled; already applied)</h3><ul>" + "".join(
            f"<li>{escape(_swap_line(s))}</li>" for s in swaps) + "</ul>"
    warnings = summary.get("warnings") or []
    if warnings:
        lists += "<h3>Warnings</h3><ul>" + "".join(f"<li>{escape(w)}</li>" for w in warnings) + "</ul>"
    return f'<section id="summary"><h2>Summary</h2><dl class="numbers">{cards}</dl>{lists}</section>'


def left_out_section(q: TakeQuality, summary: dict) -> str:
    outliers = summary.get("outlier_markers")
    if outliers is None:
        per_marker = "<p>Not solved.</p>"
    elif outliers:
        per_marker = '<ul id="outliers" class="chips">' + "".join(
            f'<li data-marker="{escape(n)}">{escape(n)} <b>{c}</b></li>'
            for n, c in sorted(outliers.items(), key=lambda kv: -kv[1])) + "</ul>"
    else:
        per_marker = "<p>None: every labelled sample was used.</p>"
    never = q.numbers.get("never_seen") or []
    unlabelled = summary.get("unlabelled_trajectories")
    return ('<section id="left-out"><h2>What the solve left out</h2>'
            '<h3>Outlier samples per marker</h3><p class="note">labelled samples further from the solved '
            'skeleton than the outlier distance: likely mislabels, filled like gaps; check these labels</p>'
            + per_marker
            + f'<h3>Markers never seen</h3><p id="never-seen">{escape(", ".join(never)) if never else "None."}</p>'
            + f'<h3>Unlabelled trajectories</h3><p id="unlabelled">{escape(shown(unlabelled, "", "-"))} raw '
              "trajectories got no label (written as *N in the labelled C3D)</p></section>")


def marker_table(q: TakeQuality, summary: dict) -> str:
    outliers = summary.get("outlier_markers") or {}
    worst = set(q.numbers["worst_markers"])
    head = ('<th data-type="text">Marker</th><th data-type="text">Part</th>'
            + "".join(f'<th data-type="number">{escape(h)}</th>' for h, _, _ in COLUMNS)
            + '<th data-type="number">Left out (samples)</th>')
    rows = []
    for name in q.names:
        row = q.numbers["markers"][name]
        cells = [f"<td>{escape(name)}</td>", f"<td>{escape(PART_TITLES.get(row['part'], row['part']))}</td>"]
        for _, key, fmt in COLUMNS:
            v = row[key]
            cells.append(f'<td data-value="{v}"{" class=zero" if not v else ""}>{fmt.format(v)}</td>')
        n = outliers.get(name, 0)
        cells.append(f'<td data-value="{n}"{" class=zero" if not n else ""}>{n}</td>')
        cls = ' class="worst"' if name in worst else ""
        rows.append(f'<tr{cls} data-marker="{escape(name)}">' + "".join(cells) + "</tr>")
    return ('<section id="markers"><h2>Markers</h2><p class="note">Click a column header to sort; the '
            "worst markers (most missing + unsure) are marked red.</p>"
            f'<table id="marker-table" class="sortable"><thead><tr>{head}</tr></thead><tbody>'
            + "".join(rows) + "</tbody></table></section>")


def report_html(q: TakeQuality, summary: dict) -> str:
    seconds = q.n_frames / q.frame_rate if q.frame_rate > 0 else 0.0
    sub = f"layout {q.layout} ({len(q.names)} markers), {q.n_frames} frames at {q.frame_rate:g} Hz ({seconds:.2f} s)"
    if summary.get("input"):
        sub += f", from {summary['input']}"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>RoMo report: {escape(q.take)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{escape(q.take)}: capture quality</h1><p class=\"sub\">{escape(sub)}</p></header>"
            + summary_section(q, summary)
            + '<section id="timeline-section"><h2>Timeline</h2><p class="note">Hover a stripe for the marker\'s '
              'numbers and the frames of each stretch that is not measured.</p><div class="scroll">'
            + timeline_svg(q) + "</div></section>"
            + left_out_section(q, summary) + marker_table(q, summary)
            + '<footer class="note">Written by RoMo for Blender.</footer>'
            f"<script>{SCRIPT}</script></body></html>\n")


def write_report_html(path, q: TakeQuality, summary: dict) -> str:
    page = report_html(q, summary)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(page)
    return str(path)
