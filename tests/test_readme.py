"""The README is what a new user reads first: its commands, tables and links must be the real ones."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- begin results/benchmark.md -->", "<!-- end results/benchmark.md -->"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    command = readme.split("# 2. install and run the tests\n", 1)[1].split("\n", 1)[0]
    ci = (ROOT / ".ci" / "run").read_text().strip().split("\n")[-1]
    assert command == ci


def test_the_readme_shows_the_committed_tables():
    """The tables in the README are results/benchmark.md as the benchmark wrote it, not a copy that can
    drift: after regenerating the report, paste it between the two markers again."""
    readme = (ROOT / "README.md").read_text()
    assert readme.count(BEGIN) == 1 and readme.count(END) == 1
    shown = readme.split(BEGIN, 1)[1].split(END, 1)[0].strip("\n")
    assert shown == (ROOT / "results" / "benchmark.md").read_text().strip("\n")


def _slug(heading: str) -> str:  # GitHub's anchors: lower case, punctuation dropped, spaces to hyphens
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(text: str) -> set:
    out, fence = set(), False
    for line in text.split("\n"):
        if line.startswith("```"):
            fence = not fence
        elif not fence and re.match(r"^#{1,6} ", line):
            out.add(_slug(line.lstrip("#")))
    return out


def test_every_link_in_the_docs_leads_somewhere():
    """Relative links (files and #sections) in the README and the results log resolve."""
    broken = []
    for doc in (ROOT / "README.md", ROOT / "docs" / "results_log.md"):
        text = doc.read_text()
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"^[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            f = (doc.parent / path).resolve() if path else doc
            if not f.exists():
                broken.append(f"{doc.name}: {target} (no such file)")
            elif anchor and f.suffix == ".md" and anchor not in _anchors(f.read_text()):
                broken.append(f"{doc.name}: {target} (no such section)")
    assert not broken, broken
