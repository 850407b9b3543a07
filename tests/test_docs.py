"""The docs link only files that exist in the repository (the report's videos included)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md")),
        *sorted((ROOT / "src" / "cueball" / "checkpoints").glob("*.md"))]
LINK = re.compile(r"\]\(([^)\s]+)\)")


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_point_at_files_in_the_repository(doc):
    missing = []
    for match in LINK.finditer(doc.read_text()):
        target = match.group(1).split("#")[0]
        if target and "://" not in target and not target.startswith("mailto:"):
            if not (doc.parent / target).exists():
                missing.append(target)
    assert not missing, f"{doc.name} links files that are not there: {missing}"


def test_published_videos_are_small_gifs():
    gifs = sorted((ROOT / "docs" / "results" / "imagine").glob("*/imagination.gif"))
    assert gifs and not list((ROOT / "docs" / "results").rglob("*.mp4"))
    assert all(g.read_bytes()[:6] in (b"GIF87a", b"GIF89a") for g in gifs)
    assert all(g.stat().st_size < 1_000_000 for g in gifs)
