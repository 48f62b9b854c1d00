"""The user documents: a short README, no work-period labels, generated tables that cannot
drift from ``reports/bench.json``, relative links that resolve, no comment citing a README
heading."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from armreflex.app.report import BenchFile
from armreflex.app.report.tables import BEGIN, END, headline_block, results_document

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
DOCS = sorted((REPO / "docs").rglob("*.md"))
BENCH = REPO / "reports" / "bench.json"
SKIP_DIRS = {".git", ".venv", "build", "out", "node_modules", "sim_build", ".pytest_cache"}

WORK_PERIOD = re.compile(
    r"\b[Ss]essions? \d+"            # "session 18", "sessions 19–21"
    r"|\b[Ss]ession-\d+"             # "the session-17 experiment"
    r"|\bS\d{1,2}\b"                 # "S21"
    r"|\b[Ww]ork[- ]periods? \d+"    # "work period 3"
    r"|\b(?:this|that|the) session'?s?\b(?! *\))"  # "this session", "the session's time"
)
"""Numbered work-period labels (and references to "this session") that dates replace."""
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
README_HEADING = re.compile(
    r"README[^\n]{0,80}?([\"“](?!README)[A-Z][^\"”\n]*[\"”]|\bsections?\b|\bheadings?\b)")


def _markdown_files() -> list[Path]:
    return [README, *DOCS]


def _without_code(text: str) -> str:
    """``text`` without fenced code blocks and inline code (their brackets are not links)."""
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def test_readme_is_short():
    lines = README.read_text().splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines; keep it at most 300"


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_no_work_period_labels(path):
    hits = [f"{path.relative_to(REPO)}:{n}: {m.group(0)!r}"
            for n, line in enumerate(path.read_text().splitlines(), 1)
            for m in WORK_PERIOD.finditer(line)]
    assert not hits, "work-period labels (give dates instead):\n" + "\n".join(hits)


def test_work_period_pattern_can_fail():
    for text in ("in session 18", "sessions 19–21", "the S21 runs", "work period 3",
                 "for the session's time", "The session-17 experiment"):
        assert WORK_PERIOD.search(text), text
    for text in ("ends the session)", "`sessions`", "2026-12-18", "S_p"):
        assert not WORK_PERIOD.search(text), text


def test_readme_headline_is_the_generated_one():
    bench = BenchFile.load(BENCH)
    block = headline_block(bench, bench.date(), "docs/results.md")
    lines = README.read_text().splitlines()
    assert BEGIN in lines and END in lines, "README.md lost its headline markers"
    got = lines[lines.index(BEGIN):lines.index(END) + 1]
    assert got == block, "README's headline drifted from reports/bench.json: run " \
                         "`armreflex report results`"


def test_results_page_is_the_generated_one():
    bench = BenchFile.load(BENCH)
    page = (REPO / "docs" / "results.md").read_text()
    assert page == results_document(bench, bench.date(), "../reports"), \
        "docs/results.md drifted from reports/bench.json: run `armreflex report results`"


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(path):
    broken = []
    for target in LINK.findall(_without_code(path.read_text())):
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue  # a URL or an anchor on the same page
        file = target.split("#", 1)[0]
        if not (path.parent / file).exists():
            broken.append(target)
    assert not broken, f"{path.relative_to(REPO)}: links to missing files: {broken}"


def _source_files() -> list[Path]:
    out = []
    for ext in ("*.py", "*.toml"):
        for f in REPO.rglob(ext):
            if not SKIP_DIRS.intersection(f.relative_to(REPO).parts):
                out.append(f)
    return out


def test_no_comment_cites_a_readme_heading():
    hits = []
    for f in _source_files():
        if f == Path(__file__).resolve():
            continue  # this file spells the pattern out
        for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1):
            if "README" in line and README_HEADING.search(line):
                hits.append(f"{f.relative_to(REPO)}:{n}: {line.strip()}")
    assert not hits, "comments citing README headings (cite a docs page or the code):\n" + \
        "\n".join(hits)


def test_readme_heading_pattern_can_fail():
    assert README_HEADING.search('# see the README\'s "Results" for the figures')
    assert README_HEADING.search("# bounded at 3 (README, Results section)")
    assert not README_HEADING.search("the README's headline block between markers")
    assert not README_HEADING.search('README = Path("README.md")')


CITED = re.compile(r"(?<![\w/.-])(?:\.\./)*((?:reports|models)/(?:[\w.*<>+-]|/|\{[\w.,-]*\})*)")
"""A ``reports/…`` or ``models/…`` path in a document (``../`` prefixes dropped)."""
PLACEHOLDER = re.compile(r"(?<=[_/])[A-Z](?=[_./])")
"""A lone capital between separators stands for a name, as ``fade03_P_S.json`` (planner, scene)."""


def _expand(path: str) -> list[str]:
    """``path`` with its first ``{a,b}`` expanded, recursively."""
    m = re.search(r"\{([^}]*)\}", path)
    if m is None:
        return [path]
    return [p for alt in m.group(1).split(",")
            for p in _expand(path[:m.start()] + alt + path[m.end():])]


def _missing_citations(text: str) -> list[str]:
    """The ``reports/`` and ``models/`` paths cited in ``text`` that match no file.

    A path matches when each ``{a,b}`` alternative of it (a glob, placeholders as ``*``)
    names a file or folder, or is the stem of one: a model's name
    (``models/seeds/local_sac_seed1``), or a report kept compressed (``X.json`` for
    ``X.json.gz``, which ``common.files.read_text`` reads in its place). Not checked:
    paths with ``<…>`` placeholders, and SB3 ``.zip`` files under models/, which the
    documents name as what training writes (none is kept:
    :func:`test_no_sb3_model_or_replay_buffer_is_kept`).
    """
    missing = []
    for cited in sorted(set(CITED.findall(text))):
        path = cited.rstrip(".")
        if "<" in path or (path.startswith("models/") and path.endswith(".zip")):
            continue
        pattern = PLACEHOLDER.sub("*", path.rstrip("/"))
        if not all(any((*REPO.glob(p), *REPO.glob(p + ".*"))) for p in _expand(pattern)):
            missing.append(path)
    return missing


@pytest.mark.parametrize("path", _markdown_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_cited_reports_and_models_exist(path):
    missing = _missing_citations(path.read_text())
    assert not missing, f"{path.relative_to(REPO)} cites files that do not exist: {missing}"


def test_cited_paths_check_can_fail():
    assert _missing_citations("rows in `reports/learning/none.json` and models/nope.npz.") == [
        "models/nope.npz", "reports/learning/none.json"]
    assert _missing_citations("`reports/learning/scratch_fade/seed{0,7}_400000/`") == [
        "reports/learning/scratch_fade/seed{0,7}_400000/"]
    assert not _missing_citations(  # a placeholder, a glob, a .gz kept, a folder, a link
        "`reports/learning/apf_goal_fade/fade03_P_S.json`, `models/seeds/*.ckpt/validation.csv`,"
        " `reports/learning/chaos/floor_fade0.301_dynamic-fast.json`, reports/cells/,"
        " ![x](../reports/learning/learning_curve.png), `models/<name>.ckpt/`")


def test_no_sb3_model_or_replay_buffer_is_kept():
    """models/ keeps policies and images; an SB3 zip or a replay buffer is retrained, not kept."""
    kept = [p for top in ("models", "reports") for pattern in ("**/*.zip", "**/*.pkl",
                                                               "**/replay_buffer*")
            for p in (REPO / top).glob(pattern)]
    assert not kept, f"SB3 models or replay buffers in the repository: {kept}"
