"""The documentation stays inside the repository and in step with the code.

- Every relative link in README.md and docs/*.md points at an existing file in the
  repository, and every ``#anchor`` on a link to a Markdown page names one of its headings.
- Every ``docs/<page>.md`` that a source file names exists.
- No tracked file points outside the repository at the project's background notes (a
  user's clone does not have them).
- docs/cli.md (or the page that owns a command) documents every subcommand and option.
"""

from __future__ import annotations

import argparse
import re
import subprocess
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


# Built from pieces so that this file does not match itself.
FORBIDDEN = ("../" + "shared", "shared" + "/docs", "shared" + "/data", "/work/" + "shared")

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.M | re.S)
_CODE_SPAN = re.compile(r"`[^`\n]*`")
_INLINE_LINK = re.compile(
    r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)"
)
_REF_DEF = re.compile(r"^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$", re.M)
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
_HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.M)
_DOCS_MENTION = re.compile(r"\bdocs/[\w./-]+\.md\b")


def tracked_files() -> list[Path]:
    """The repository's tracked files (git), or every file outside ignored folders."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout
        return [ROOT / p for p in out.decode().split("\0") if p and (ROOT / p).is_file()]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", ".venv", "recordings", "build", "dist", "__pycache__", "node_modules"}
        return [
            p
            for p in ROOT.rglob("*")
            if p.is_file() and not skip.intersection(p.relative_to(ROOT).parts)
        ]


def doc_pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def strip_code(text: str) -> str:
    """Markdown text without fenced blocks and code spans (links there are not links)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def links(page: Path) -> list[str]:
    text = strip_code(page.read_text(encoding="utf-8"))
    return _INLINE_LINK.findall(text) + _REF_DEF.findall(text)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"`([^`]*)`", r"\1", heading)
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)  # a link's text stays
    text = re.sub(r"[^\w\- ]", "", text.lower())
    return text.replace(" ", "-")


@cache
def anchors(page: Path) -> frozenset[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in _HEADING.findall(_FENCE.sub("", page.read_text(encoding="utf-8"))):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return frozenset(out)


def relative(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def check_link(page: Path, target: str) -> str | None:
    """Why ``target`` (a link on ``page``) is broken, or None if it is fine."""
    if _SCHEME.match(target) or target.startswith("//"):
        return None  # an external address: not checked here
    path_part, _, anchor = target.partition("#")
    dest = (page.parent / path_part).resolve() if path_part else page
    try:
        name = relative(dest)
    except ValueError:
        return f"{target} points outside the repository"
    if not dest.exists():
        return f"{target}: {name} does not exist"
    if anchor and dest.suffix == ".md" and anchor not in anchors(dest):
        return f"{target}: {name} has no heading with anchor #{anchor}"
    return None


def test_the_docs_exist_and_have_links() -> None:
    pages = doc_pages()
    assert (ROOT / "docs" / "index.md") in pages
    assert sum(len(links(p)) for p in pages) > 50  # the extraction finds the links


def test_link_extraction_finds_what_a_reader_clicks() -> None:
    sample = "[a](x.md) ![img](img/p.png) `[not](code.md)` [b](y.md#part)\n[ref]: z.md\n"
    page = ROOT / "docs" / "sample.md"
    text = strip_code(sample)
    found = _INLINE_LINK.findall(text) + _REF_DEF.findall(text)
    assert found == ["x.md", "img/p.png", "y.md#part", "z.md"]
    assert check_link(page, "no-such-page.md") is not None
    assert check_link(page, "../../outside.md") is not None
    assert slug("The driver: `planner.khepera.Khepera`") == "the-driver-plannerkheperakhepera"


@pytest.mark.parametrize("page", doc_pages(), ids=relative)
def test_every_relative_link_points_at_an_existing_file(page: Path) -> None:
    broken = [why for target in links(page) if (why := check_link(page, target))]
    assert not broken, f"{relative(page)}: broken links:\n" + "\n".join(broken)


def test_every_docs_page_named_in_the_sources_exists() -> None:
    missing = []
    for path in tracked_files():
        if (
            path.suffix not in (".py", ".toml", ".md", ".cfg", ".txt")
            or path.parent == ROOT / "docs"
        ):
            continue
        for name in set(_DOCS_MENTION.findall(path.read_text(encoding="utf-8", errors="replace"))):
            if not (ROOT / name).exists():
                missing.append(f"{relative(path)} names {name}")
    assert not missing, "\n".join(missing)


def test_no_tracked_file_points_outside_the_repository() -> None:
    offenders = []
    for path in tracked_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary
        for n, line in enumerate(text.splitlines(), 1):
            if any(bad in line for bad in FORBIDDEN):
                offenders.append(f"{relative(path)}:{n}: {line.strip()}")
    assert not offenders, "references outside the repository:\n" + "\n".join(offenders)


# ------------------------------------------------------------------ the CLI reference


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def options(parser: argparse.ArgumentParser) -> list[str]:
    """Each option's longest spelling (``--record``), help left out."""
    return [
        max(action.option_strings, key=len)
        for action in parser._actions
        if action.option_strings and not isinstance(action, argparse._HelpAction)
    ]


def sections() -> dict[str, str]:
    """Heading -> text, for every ``#`` section of every docs page."""
    out: dict[str, str] = {}
    for page in sorted((ROOT / "docs").glob("*.md")):
        parts = re.split(r"^(#{2,6}\s+.+)$", page.read_text(encoding="utf-8"), flags=re.M)
        for heading, body in zip(parts[1::2], parts[2::2], strict=True):
            out[f"{relative(page)}: {heading}"] = body
    return out


def documented(command: str, opts: list[str]) -> list[str]:
    """What is missing from the section headed `` `khsim COMMAND...` `` in docs/."""
    heading = re.compile(r"^#{2,6}\s+`khsim " + re.escape(command) + r"(\s[^`]*)?`")
    found = [body for head, body in sections().items() if heading.match(head.split(": ", 1)[1])]
    if not found:
        return [f"no section headed `khsim {command}` in docs/ (add one to docs/cli.md)"]
    text = "\n".join(found)
    return [f"`khsim {command}` {opt} is not documented" for opt in opts if opt not in text]


def test_the_cli_reference_covers_every_command_and_option() -> None:
    from khsim.cli import build_parser

    missing = []
    for name, sub in subcommands(build_parser()).items():
        nested = subcommands(sub)
        missing += documented(name, options(sub))
        for inner, parser in nested.items():
            text = "\n".join(sections().values())
            if f"khsim {name} {inner}" not in text:
                missing.append(f"`khsim {name} {inner}` is not documented")
            missing += [
                f"`khsim {name} {inner}` {opt} is not documented"
                for opt in options(parser)
                if opt not in text
            ]
    assert not missing, "\n".join(missing)
