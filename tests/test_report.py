"""Reports: the files are there, the PNGs are real images, the Markdown links resolve."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
from _verify_helpers import calibrated, verified_calibrated
from matplotlib.image import imread

from tactcal.errors import InputError
from tactcal.result.report import check_report_dir, write_calibration_report, write_verification_report

SEED = 1  # test_verify.py verifies this seed's calibration too: both share the cached runs


def _assert_png(path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])  # IHDR
    assert w > 200 and h > 200
    img = imread(path)  # decodes the whole image
    assert img.shape[:2] == (h, w)
    assert np.ptp(img[..., :3]) > 0.5  # something is drawn, not a blank canvas


def _assert_links(md_path) -> None:
    text = md_path.read_text()
    links = set(re.findall(r"\]\(([^)]+)\)", text))
    assert links
    for link in links:
        assert (md_path.parent / link).is_file(), link


def test_calibration_report(tmp_path) -> None:
    result, truth = calibrated(SEED)
    out = tmp_path / "cal"
    paths = write_calibration_report(result, out, truth=truth)
    names = {p.name for p in paths}
    assert names == {"normal.png", "translation.png", "contacts.png", "residuals.png", "report.md",
                     "report.html"}
    for p in paths:
        if p.suffix == ".png":
            _assert_png(p)
    md = (out / "report.md").read_text()
    assert "Error against the true tool" in md
    assert md.count("| ep2 |") >= 1 and "refined (batch)" in md
    _assert_links(out / "report.md")
    _assert_page(out, ["normal.png", "translation.png", "contacts.png", "residuals.png"])
    page = (out / "report.html").read_text()
    assert "refined (batch)" in page and "<h2>Provenance</h2>" in page
    assert "tactcal_version" in md and "tactcal_version" in page
    assert not list(out.glob(".*.tmp"))  # atomic writes leave no temporaries
    # a second report into the same, now non-empty, directory needs force
    with pytest.raises(InputError, match="not empty"):
        write_calibration_report(result, out, truth=truth)
    write_calibration_report(result, out, force=True)  # without truth: plain estimates
    assert "Error against the true tool" not in (out / "report.md").read_text()


def test_verification_report(tmp_path) -> None:
    v = verified_calibrated(SEED)
    out = tmp_path / "ver"
    paths = write_verification_report(v, out, truth=np.eye(4))
    assert {p.name for p in paths} == {"contacts.png", "pivot.png", "tracking.png", "chain.png",
                                       "report.md", "report.html"}
    for p in paths:
        if p.suffix == ".png":
            _assert_png(p)
    md = (out / "report.md").read_text()
    assert ("**PASS**" if v.passed else "**FAIL**") in md
    for c in v.checks:
        assert f"| {c.name} | {c.value:.3f}" in md
    _assert_links(out / "report.md")
    _assert_page(out, ["contacts.png", "pivot.png", "tracking.png", "chain.png"])
    page = (out / "report.html").read_text()
    assert ("<strong>PASS</strong>" if v.passed else "<strong>FAIL</strong>") in page


def _assert_page(out, pngs: list[str]) -> None:
    """report.html stands alone: every plot inlined byte for byte, nothing to fetch."""
    import base64
    from html.parser import HTMLParser

    page = (out / "report.html").read_text()
    srcs, hrefs = [], []

    class Collect(HTMLParser):
        def handle_starttag(self, tag, attrs):
            a = dict(attrs)
            if tag == "img":
                srcs.append(a["src"])
            if tag == "a":
                hrefs.append(a["href"])

    Collect().feed(page)
    assert len(srcs) == len(pngs) and all(s.startswith("data:image/png;base64,") for s in srcs)
    inlined = {base64.b64decode(s.split(",", 1)[1]) for s in srcs}
    assert inlined == {(out / name).read_bytes() for name in pngs}
    assert hrefs and all(h.startswith("#plot-") for h in hrefs)  # links to the inlined plots


def test_the_page_escapes_what_it_shows() -> None:
    from tactcal.result.report_html import to_html

    page = to_html("# a <b> & c\n\n| k | v |\n|---|---:|\n| <script> | 1 |\n", {}, "t<")
    assert "<script>" not in page.split("</style>")[1] and "&lt;script&gt;" in page
    assert "<h1>a &lt;b&gt; &amp; c</h1>" in page and "<td class=r>1</td>" in page


def test_report_dir_rules(tmp_path) -> None:
    check_report_dir(tmp_path / "new", force=False)  # a new directory is fine
    (tmp_path / "empty").mkdir()
    check_report_dir(tmp_path / "empty", force=False)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        check_report_dir(tmp_path / "file", force=True)
