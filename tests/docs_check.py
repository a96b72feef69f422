"""The documentation's generated parts and links: the README and every page of docs/.

Each page may embed a committed file between `<!-- begin PATH -->` and `<!-- end PATH -->`
markers (PATH relative to the repository); the copy must be the file's current text, so a
page never shows numbers the results do not have. Every relative link and image must name
a file that exists and, after `#`, a heading of that file (GitHub's anchors).

    python tests/docs_check.py            # list stale embeds and broken links (exit 1 if any)
    python tests/docs_check.py --refresh  # rewrite every embed from its file
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
EMBED = re.compile(r"<!-- begin (?P<path>\S+) -->\n(?P<body>.*?)<!-- end (?P=path) -->",
                   re.S)
LINK = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def pages(repo: Path = REPO) -> list[Path]:
    """The README, the CHANGELOG and every Markdown page under docs/."""
    found = [repo / "README.md", repo / "CHANGELOG.md", *sorted((repo / "docs").glob("*.md"))]
    return [page for page in found if page.exists()]


def embeds(page: Path, repo: Path = REPO) -> list[tuple[str, bool]]:
    """(path, current) for each embedded block of `page`; a block whose file is missing
    is not current."""
    out = []
    for match in EMBED.finditer(page.read_text()):
        source = repo / match["path"]
        current = source.exists() and match["body"].strip() == source.read_text().strip()
        out.append((match["path"], current))
    return out


def refresh(page: Path, repo: Path = REPO) -> None:
    """Rewrite every embedded block of `page` from its file."""
    def paste(match: re.Match) -> str:
        body = (repo / match["path"]).read_text().strip()
        return f"<!-- begin {match['path']} -->\n{body}\n<!-- end {match['path']} -->"
    page.write_text(EMBED.sub(paste, page.read_text()))


def anchors(page: Path) -> set[str]:
    """GitHub's anchor of each heading of `page`: lower case, punctuation but hyphens
    and underscores dropped, spaces to hyphens, a repeated one numbered -1, -2, ..."""
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", page.read_text()).splitlines():
        heading = re.match(r"#{1,6} (.*)", line)
        if not heading:
            continue
        slug = re.sub(r"[^\w\- ]", "", heading[1].strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def broken_links(page: Path) -> list[str]:
    """The relative links and images of `page` (outside code) that name no file or no
    heading."""
    text = FENCE.sub("", page.read_text())
    text = "\n".join(line for line in text.splitlines() if not line.startswith("    "))
    text = re.sub(r"`[^`\n]*`", "", text)
    out = []
    for match in LINK.finditer(text):
        target = match["target"]
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        if not linked.exists():
            out.append(f"{target} (no such file)")
        elif anchor and (linked.suffix != ".md" or anchor not in anchors(linked)):
            out.append(f"{target} (no such heading)")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--refresh", action="store_true", help="rewrite every embed")
    args = parser.parse_args(argv)
    problems = []
    for page in pages():
        if args.refresh:
            refresh(page)
        name = page.relative_to(REPO)
        problems += [f"{name}: stale copy of {path}" for path, ok in embeds(page) if not ok]
        problems += [f"{name}: broken link {link}" for link in broken_links(page)]
    print("\n".join(problems) or "docs: every embed current, every link resolves")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
