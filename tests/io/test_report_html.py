"""The HTML report read back with html.parser: every marker row, the SVG timeline, the
summary and what the solve left out, nothing fetched from outside the file."""

import re
from html.parser import HTMLParser

import pytest

from report_takes import GAP, NEVER, synthetic_quality, synthetic_summary
from romo_blender.io.report_html import report_html, write_report_html


class Page(HTMLParser):
    """Tags with their attributes, the text inside each element with an id, and where the
    parser stands (which table body, which svg)."""

    def __init__(self, text):
        super().__init__()
        self.tags, self.ids, self.open_ids = [], {}, []
        self.stack = []
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs, [t for t, _ in self.stack]))
        if tag not in ("br", "meta", "img", "input", "link", "hr"):  # HTML void elements
            self.stack.append((tag, attrs.get("id")))
            if attrs.get("id"):
                self.ids[attrs["id"]] = ""

    def handle_startendtag(self, tag, attrs):
        self.tags.append((tag, dict(attrs), [t for t, _ in self.stack]))

    def handle_endtag(self, tag):
        while self.stack:
            t, _ = self.stack.pop()
            if t == tag:
                break

    def handle_data(self, data):
        for _, i in self.stack:
            if i:
                self.ids[i] += data

    def find(self, tag, inside=None, **attrs):
        return [a for t, a, parents in self.tags
                if t == tag and (inside is None or inside in parents) and all(a.get(k) == v for k, v in attrs.items())]


@pytest.fixture(scope="module")
def page():
    q = synthetic_quality()
    return q, report_html(q, synthetic_summary(q))


def test_every_marker_has_a_table_row_and_a_timeline_row(page):
    q, text = page
    p = Page(text)
    rows = [a["data-marker"] for a in p.find("tr", inside="tbody") if "data-marker" in a]
    assert rows == q.names
    svg_rows = [a["data-marker"] for a in p.find("g", inside="svg") if a.get("class") == "marker-row"]
    assert svg_rows == q.names
    assert p.find("svg", id="timeline")
    assert [a.get("data-type") for a in p.find("th", inside="table") if a.get("data-type")][:7] == \
        ["text", "text", "number", "number", "number", "number", "number"]
    worst = [a["data-marker"] for a in p.find("tr", inside="tbody") if a.get("class") == "worst"]
    assert set(worst) == set(q.numbers["worst_markers"]) and GAP[0] in worst


def test_the_timeline_has_names_ticks_legend_and_title(page):
    q, text = page
    svg = text[text.index("<svg"):text.index("</svg>")]
    for name in q.names:
        assert f">{name}</text>" in svg
    for label in ("100", "200", "400", "0 s", "1 s", "4 s", "measured", "gap-filled", "unsure label", "missing",
                  "outside first..last sighting", "synthetic take - marker quality", "body (57 markers)",
                  "left hand (10 markers)", "right hand (10 markers)"):
        assert label in svg, label
    assert f"{GAP[0]}: missing, frames {GAP[1] + 1}-{GAP[2]}" in svg  # the gap's tooltip, frames from 1


def test_summary_and_what_the_solve_left_out(page):
    q, text = page
    p = Page(text)
    summary = p.ids["summary"]
    for shown in ("98.2 %", "0.951", "1.37 mm", "Flip frames3", "Filled samples30", "Outlier samples9",
                  "LTHI and LKNE", "look swapped for the whole take"):
        assert shown in summary, shown
    left = p.ids["left-out"]
    assert "RKNE 7" in p.ids["outliers"] and "LTOE 2" in p.ids["outliers"]
    assert p.ids["never-seen"] == NEVER and "12 raw" in p.ids["unlabelled"] and "Unlabelled" in left


def test_no_solve_says_so():
    q = synthetic_quality(n_frames=50)
    p = Page(report_html(q, {"markers_present_percent": 99.0, "mean_confidence": 0.9}))
    assert "Marker residualnot solved" in p.ids["summary"] and "Not solved." in p.ids["left-out"]


def test_self_contained_and_escaped(tmp_path):
    q = synthetic_quality(n_frames=60, take='<b>take</b> & "co"')
    path = write_report_html(tmp_path / "r.html", q, {"warnings": ["<script>alert(1)</script>"]})
    text = open(path, encoding="utf-8").read()
    assert not re.search(r"(?i)(https?:|file:|ftp:)?//[a-z0-9-]+(\.[a-z0-9-]+)+", text)  # no URL, even scheme-less
    assert "url(" not in text and "@import" not in text
    p = Page(text)
    for tag, attrs, _ in p.tags:
        assert not any(k in ("src", "href") for k in attrs), (tag, attrs)
        assert tag not in ("link", "iframe", "img", "object", "embed")
    assert len(p.find("script")) == 1 and len(p.find("style")) >= 1
    assert "<b>take</b>" not in text and "&lt;b&gt;take&lt;/b&gt; &amp; &quot;co&quot;" in text
    assert "<script>alert(1)" not in text


def test_each_take_check_kind_is_told_in_its_own_words():
    from romo_blender.io.report_html import _swap_line
    rows = {"swap": {"a": "LTHI", "b": "LKNE", "agreement": -0.8, "votes": 25},
            "filled": {"a": "RIHAND", "b": "", "agreement": -0.004, "votes": 1, "kind": "filled", "frames": 240},
            "absent": {"a": "RTIB", "b": "RKNE", "agreement": 0.08, "votes": 1, "kind": "absent"},
            "segment": {"a": "LELB", "b": "LBEL", "agreement": 0.6, "votes": 0, "kind": "segment"},
            "contested": {"a": "RIWR", "b": "", "agreement": 0.8, "votes": 0, "kind": "contested", "frames": 120}}
    lines = {k: _swap_line(v) for k, v in rows.items()}
    assert len(set(lines.values())) == len(lines)  # none falls back to another kind's sentence
    assert "120 unlabelled samples" in lines["contested"] and "holder there unlabelled" in lines["contested"]
    assert "80 % of the spread" in lines["contested"]
