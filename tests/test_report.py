"""The HTML report: its tables beside the paper's, its pictures embedded, its episodes with their
decisions; and, in a real browser (headless Chromium), a page that runs its script without an error,
opens an episode at a decision from the address and renders to a screenshot."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest

from trajwp.cli.main import main
from trajwp.report.html_report import markdown_table_html

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def test_markdown_tables_become_html_tables():
    html = markdown_table_html("intro **bold**\n\n| a | b |\n|---|---|\n| 1 | `x` |\n")
    assert "<p>intro <b>bold</b></p>" in html
    assert "<thead><tr><th>a</th><th>b</th></tr></thead>" in html and "<td><code>x</code></td>" in html
    assert "---" not in html


def _episodes(out):
    rows = [
        json.loads(line) for line in (out / "tables/nav/runs/twp_val_unseen/episodes.jsonl").read_text().splitlines()
    ]
    return sorted(rows, key=lambda r: r["episode_id"])


def test_the_report_holds_the_tables_figures_and_episodes(tiny_reproduction, tmp_path):
    out, _, _ = tiny_reproduction
    page = tmp_path / "page.html"
    assert main(["report", "--run", str(out), "--out", str(page), "--episodes", "2"]) == 0
    html = page.read_text()
    for caption in ("Table 1:", "Table 2:", "Table 3:", "Table 4:", "Figure 3:", "Figure 5:"):
        assert caption in html, caption
    assert "paper: TWP + TEN (R2R-CE)" in html and "4.67 / 67.1 / 59.2 / 50.7 / 0.05" in html  # the paper beside ours
    assert not re.search(r'(src|href)="(https?:)?//', html)  # nothing from the network
    assert len(re.findall(r'<img class="figure" alt="[^"]*" src="data:image/png;base64,', html)) == 2
    rows = _episodes(out)[:2]
    for row in rows:
        section = html[html.index(f'id="episode-{row["episode_id"]}"') :]
        section = section[: section.index("</details>")]
        assert f'data-steps="{len(row["decisions"])}"' in section
        assert '<svg class="map"' in section and 'href="data:image/png;base64,' in section
        assert section.count('class="decision"') == len(row["decisions"])
        candidates = sum(len(d["candidates"]) for d in row["decisions"])
        assert section.count('class="reachable"') + section.count('class="unreachable"') == candidates
        assert section.count('class="executed"') == len(row["decisions"]) + 1


def test_a_folder_that_is_no_run_is_refused(tmp_path, capsys):
    assert main(["report", "--run", str(tmp_path)]) == 2
    assert "not a reproduction (no reproduce.json) nor a demo folder" in capsys.readouterr().err


@pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (Debian's chromium package; .ci/run installs it)")
def test_the_report_in_headless_chromium(tiny_reproduction, tmp_path):
    out, _, _ = tiny_reproduction
    page = out / "report.html"
    row = next(r for r in _episodes(out) if r["decisions"])
    steps = len(row["decisions"])
    base = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0"]
    address = f"file://{page}#episode-{row['episode_id']}:0"
    shown = subprocess.run([*base, "--dump-dom", address], capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    dom = shown.stdout
    assert re.search(r'<body[^>]*data-ready="1"', dom), "the script did not finish"
    assert "data-errors" not in dom and "Uncaught" not in shown.stderr
    assert "Table 1: waypoint predictors" in dom and "Table 4: ablation" in dom
    section = dom[dom.index(f'id="episode-{row["episode_id"]}"') :]
    section = section[: section.index("</details>")]
    assert re.match(rf'id="episode-{row["episode_id"]}" data-steps="{steps}" open(="")?>', section)
    assert f"decision 1 of {steps}</span>" in section  # the address picked decision 0 of that episode
    visible = re.findall(r'<g class="decision" data-step="(\d+)"(?: style="")?>', section)
    assert visible == ["0"]  # only decision 0's candidates are shown, the others are hidden
    screenshot = tmp_path / "report.png"
    taken = subprocess.run(
        [*base, "--hide-scrollbars", "--window-size=1280,2000", f"--screenshot={screenshot}", f"file://{page}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert taken.returncode == 0 and "Uncaught" not in taken.stderr, taken.stderr
    assert screenshot.stat().st_size > 50_000
