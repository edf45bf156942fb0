"""References a reader can follow: no private notes, no internal tracker numbers, no dead anchors.

Every tracked text file is scanned. It must not cite the private notes file that lived
outside this repository (:data:`PRIVATE_NOTES_NAME`) nor an internal tracker number (the
word for a tracker entry followed by a number, with or without ``#``; see the examples in
:func:`test_reference_scanner_flags_what_it_should`); an external tracker is cited by its
URL, so a line holding a ``github.com/<owner>/<repo>/issues/`` URL may say "issue". Every link to
``docs/<file>.md#<anchor>`` (and, in Markdown, every relative ``[text](<file>.md#<anchor>)``
or ``[text](#<anchor>)`` link) must name an existing file and an anchor defined in it: an
explicit ``<a id="...">`` or a heading's GitHub slug.
"""

from __future__ import annotations

import os
import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
THIS = Path(__file__).resolve()

#: Directories never scanned when git is unavailable (virtualenvs, caches, build output).
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".ruff_cache", "build", "dist", "out"}

#: Spelled in two parts so that this file does not name it either.
PRIVATE_NOTES_NAME = "NOTES" + ".md"
PRIVATE_NOTES = re.compile(re.escape(PRIVATE_NOTES_NAME))
#: Likewise the tracker word of the examples below, so this file holds no such citation.
ISSUE = "iss" + "ue"
INTERNAL_ISSUE = re.compile(r"\b[Ii]ssues?\s*#?\s*\d+")
EXTERNAL_ISSUE_URL = re.compile(r"github\.com/[\w.-]+/[\w.-]+/issues/\d+")
#: ``docs/x.md#a`` anywhere (code, TOML, Markdown), optionally behind ``./`` or ``../``.
DOCS_LINK = re.compile(r"(?<![\w/.-])((?:\.{1,2}/)*docs/[\w.-]+\.md)#([\w-]+)")
#: Markdown links with an anchor: ``](file.md#a)``, ``](../x/file.md#a)`` or ``](#a)``.
MD_LINK = re.compile(r"\]\(([\w./-]*?)#([\w-]+)\)")
EXPLICIT_ANCHOR = re.compile(r"""<a\s+(?:id|name)\s*=\s*["']([^"']+)["']""")
HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
FENCE = re.compile(r"^ {0,3}(```|~~~)")


# --------------------------------------------------------------------------- file walk
def _skipped(rel: str) -> bool:
    parts = Path(rel).parts
    return (
        any(p.startswith(".venv") or p in SKIP_DIRS or p.endswith(".egg-info") for p in parts[:-1])
        or (ROOT / rel).resolve() == THIS
    )


def tracked_files() -> list[str]:
    """Repository-relative paths: ``git ls-files``, else a walk of the tree."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60
        ).stdout
        files = [f for f in out.decode("utf-8", "surrogateescape").split("\0") if f]
    except (OSError, subprocess.SubprocessError):
        files = []
        for dirpath, dirnames, filenames in os.walk(ROOT):
            dirnames[:] = [
                d
                for d in dirnames
                if not (d.startswith(".venv") or d in SKIP_DIRS or d.endswith(".egg-info"))
            ]
            rel_dir = Path(dirpath).relative_to(ROOT)
            files += [(rel_dir / f).as_posix() for f in filenames]
    return sorted(f for f in files if not _skipped(f) and (ROOT / f).is_file())


@cache
def read_text(rel: str) -> str | None:
    """The file's text, or None for a binary (NUL bytes or not UTF-8) file."""
    data = (ROOT / rel).read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def text_files() -> list[tuple[str, str]]:
    return [(f, t) for f in tracked_files() if (t := read_text(f)) is not None]


# --------------------------------------------------------------------------- checks
def reference_problems(text: str) -> list[tuple[int, str]]:
    """``(line number, message)`` for each private-notes or internal-issue reference."""
    out = []
    for no, line in enumerate(text.splitlines(), 1):
        if PRIVATE_NOTES.search(line):
            out.append(
                (
                    no,
                    f"cites {PRIVATE_NOTES_NAME}, which is not in this repository; "
                    "link a section of docs/paper-notes.md instead",
                )
            )
        m = INTERNAL_ISSUE.search(line)
        if m and not EXTERNAL_ISSUE_URL.search(line):
            out.append(
                (
                    no,
                    f"{m.group(0)!r} is an internal tracker number; name the feature "
                    "or give the external tracker's URL",
                )
            )
    return out


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading (before de-duplication)."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # links and images: their text
    text = re.sub(r"<[^>]+>", "", text).replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text.strip().lower())
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Explicit ``<a id>``/``<a name>`` anchors and GitHub heading slugs of a Markdown text."""
    found = set(EXPLICIT_ANCHOR.findall(text))
    seen: dict[str, int] = {}
    fenced = False
    for line in text.splitlines():
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else HEADING.match(line)
        if m:
            slug = github_slug(m.group(2))
            n = seen.get(slug, 0)
            seen[slug] = n + 1
            found.add(slug if n == 0 else f"{slug}-{n}")
    return found


def link_targets(rel: str, text: str) -> list[tuple[int, str, str]]:
    """``(line, target file relative to the root, anchor)`` for every anchored docs link.

    A ``docs/x.md`` path is relative to the root, or to the file when it starts with ``./``
    or ``../``; a Markdown link target is relative to the Markdown file, as GitHub reads it.
    """
    here = Path(rel).parent
    is_md = rel.endswith(".md")
    out: list[tuple[int, str, str]] = []
    for no, line in enumerate(text.splitlines(), 1):
        for m in DOCS_LINK.finditer(line):
            path = m.group(1)
            if is_md and line[: m.start()].endswith("]("):
                continue  # a Markdown link: resolved below, relative to this file
            base = here if path.startswith(".") else Path()
            out.append((no, Path(os.path.normpath(base / path)).as_posix(), m.group(2)))
        if not is_md:
            continue
        for m in MD_LINK.finditer(line):
            path = m.group(1)
            if path and not path.endswith(".md"):
                continue
            target = rel if not path else Path(os.path.normpath(here / path)).as_posix()
            out.append((no, target, m.group(2)))
    return list(dict.fromkeys(out))


def dead_links(rel: str, text: str) -> list[tuple[int, str]]:
    """``(line number, message)`` for each anchored docs link whose file or anchor is missing."""
    out = []
    for no, target, anchor in link_targets(rel, text):
        if target == rel:
            body = text
        elif not (ROOT / target).is_file():
            out.append((no, f"links {target}#{anchor}, but {target} does not exist"))
            continue
        else:
            body = read_text(target) or ""
        if anchor not in anchors(body):
            out.append((no, f"links {target}#{anchor}, but {target} has no anchor {anchor!r}"))
    return out


def _report(problems: list[str]) -> str:
    return f"{len(problems)} problem(s):\n" + "\n".join(problems)


# --------------------------------------------------------------------------- tests
def test_the_walk_sees_the_repository() -> None:
    files = tracked_files()
    assert "README.md" in files and "docs/paper-notes.md" in files
    assert "tests/test_references.py" not in files
    assert not any(Path(f).parts[0].startswith(".venv") for f in files)


def test_no_private_notes_or_internal_issue_numbers() -> None:
    problems = [
        f"{rel}:{no}: {msg}" for rel, text in text_files() for no, msg in reference_problems(text)
    ]
    assert not problems, _report(problems)


def test_every_docs_anchor_link_resolves() -> None:
    problems = [
        f"{rel}:{no}: {msg}" for rel, text in text_files() for no, msg in dead_links(rel, text)
    ]
    assert not problems, _report(problems)


def test_paper_notes_is_linked_from_the_code() -> None:
    """The doc exists, defines its anchors, and code, tests and README point into it."""
    notes = read_text("docs/paper-notes.md")
    assert notes is not None
    defined = anchors(notes)
    used = {(t, a) for rel, text in text_files() for _, t, a in link_targets(rel, text)}
    assert {a for t, a in used if t == "docs/paper-notes.md"} <= defined
    assert len({a for t, a in used if t == "docs/paper-notes.md"}) >= 10


# --------------------------------------------------------------------------- the checks can fail
@pytest.mark.parametrize(
    ("line", "bad"),
    [
        (f"see {PRIVATE_NOTES_NAME} section 5", True),
        (f"# {ISSUE.title()} 2: all agents converge", True),
        (f"the real-Laplacian laws ({ISSUE} 6)", True),
        (f"tracked in {ISSUE} #12", True),
        (f"{ISSUE}s 3 and 4", True),
        ("PettingZoo issue https://github.com/Farama-Foundation/PettingZoo/issues/1126", False),
        ("the real-Laplacian follower laws", False),
        (f"t{ISSUE} 3 and re{ISSUE}", False),
        ("see docs/paper-notes.md#typos", False),
    ],
)
def test_reference_scanner_flags_what_it_should(line: str, bad: bool) -> None:
    assert bool(reference_problems(line)) is bad


def test_dead_links_are_found() -> None:
    text = (
        "see docs/paper-notes.md#no-such-anchor\n"
        "see docs/no-such-file.md#x\n"
        "see docs/paper-notes.md#typos\n"
    )
    assert [no for no, _ in dead_links("cplx_marl/x.py", text)] == [1, 2]
    md = "[a](paper-notes.md#typos) [b](paper-notes.md#nope) [c](#here)\n\n## Here\n"
    assert len(dead_links("docs/x.md", md)) == 1
    md_missing = "[c](#elsewhere)\n## Here\n"
    assert [no for no, _ in dead_links("docs/x.md", md_missing)] == [1]


def test_github_slugs() -> None:
    assert github_slug("The 3-D real weights M_f") == "the-3-d-real-weights-m_f"
    assert github_slug("Gain bounds: eq. (fgh3) and the sharp bound") == (
        "gain-bounds-eq-fgh3-and-the-sharp-bound"
    )
    assert github_slug("Using `TorchRL` / BenchMARL") == "using-torchrl--benchmarl"
    assert anchors('## A\n## A\n```\n## not a heading\n```\n<a id="x"></a>\n') == {"a", "a-1", "x"}
