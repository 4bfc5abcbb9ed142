"""The README and the pages under docs/ are what a new user reads first: their commands, tables and links
must be the real ones, and they speak of dates, commits and task revisions, not of work sessions."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
README_MAX_BYTES = 15360


def _block(text: str, begin: str, end: str) -> str:
    assert text.count(begin) == 1 and text.count(end) == 1, (begin, end)
    return text.split(begin, 1)[1].split(end, 1)[0].strip("\n")


def _table1(report: str) -> str:
    """Table 1 of the benchmark's report: from its heading to the next table's."""
    start = report.index("### Table 1")
    nxt = report.find("\n### ", start + 1)
    return report[start:nxt if nxt >= 0 else len(report)].strip("\n")


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    command = readme.split("# 2. install and run the tests\n", 1)[1].split("\n", 1)[0]
    ci = (ROOT / ".ci" / "run").read_text().strip().split("\n")[-1]
    assert command == ci


MARKER = re.compile(r"<!-- begin (results/[^:>]+?\.md)(: Table 1)? -->")


def test_the_docs_show_the_committed_tables():
    """The tables are a benchmark report as the benchmark wrote it, not a copy that can drift: each block
    between ``<!-- begin results/…/benchmark.md[: Table 1] -->`` and its end marker is that file (or its
    Table 1). After regenerating a report, paste it between the markers again. The README shows one
    Table 1, docs/results.md the whole report of results/benchmark.md."""
    blocks = []
    for doc in DOCS:
        text = doc.read_text()
        for m in MARKER.finditer(text):
            path, t1 = m.group(1), m.group(2) or ""
            report = (ROOT / path).read_text()
            got = _block(text, m.group(0), f"<!-- end {path}{t1} -->")
            assert got == (_table1(report) if t1 else report.strip("\n")), (doc.name, path)
            blocks.append((doc.name, path, bool(t1)))
    assert sum(d == "README.md" and t1 for d, _, t1 in blocks) == 1
    assert ("results.md", "results/benchmark.md", False) in blocks


def test_table1_is_cut_at_the_next_table():
    report = "intro\n\n### Table 1: x\n\n| a |\n\n### Table 2: y\n\n| b |\n"
    assert _table1(report) == "### Table 1: x\n\n| a |"


def test_the_readme_stays_short():
    size = len((ROOT / "README.md").read_bytes())
    assert size <= README_MAX_BYTES, f"README.md is {size} bytes; move detail to a page under docs/"


def _speaks_of_sessions(text: str) -> list:
    """Lines that speak of work sessions; pytest's scope="session" is code, not prose about work."""
    out = []
    for line in text.split("\n"):
        cleaned = re.sub(r"""scope\s*=\s*["']session["']""", "", line)
        if re.search(r"session", cleaned, re.IGNORECASE):
            out.append(line.strip()[:120])
    return out


def test_no_document_speaks_of_sessions():
    found = {doc.name: hits for doc in DOCS if (hits := _speaks_of_sessions(doc.read_text()))}
    assert not found, found


def test_the_session_check_catches_a_session_and_spares_pytest_scope():
    assert _speaks_of_sessions("made in Session 4's run")
    assert _speaks_of_sessions("the sessions-9-10 section")
    assert not _speaks_of_sessions('@pytest.fixture(scope="session")')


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


def _broken_links(doc: Path) -> list:
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text()):
        if re.match(r"^[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        f = (doc.parent / path).resolve() if path else doc
        if not f.exists():
            broken.append(f"{doc.name}: {target} (no such file)")
        elif anchor and f.suffix == ".md" and anchor not in _anchors(f.read_text()):
            broken.append(f"{doc.name}: {target} (no such section)")
    return broken


def test_every_link_in_the_docs_leads_somewhere():
    """Relative links (files and #sections) in the README and every page under docs/ resolve."""
    broken = [b for doc in DOCS for b in _broken_links(doc)]
    assert not broken, broken


def test_the_link_check_finds_a_broken_section(tmp_path):
    (tmp_path / "a.md").write_text("# Title\n\n[ok](#title) [bad](#nowhere) [file](b.md)\n")
    assert _broken_links(tmp_path / "a.md") == ["a.md: #nowhere (no such section)", "a.md: b.md (no such file)"]
