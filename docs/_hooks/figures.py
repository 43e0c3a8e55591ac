"""mkdocs hook: the figures under benchmarks/results/ appear on the results pages, with no copy in git.

A page names a figure by its path in the repository (from docs/results/:
``../../benchmarks/results/cpu-mini/learning_curves.png``), so the Markdown file shows it on a
forge's file view too. The build serves every PNG under benchmarks/results/ (run logs aside) as
``results-figures/<path below benchmarks/results>`` and rewrites those image links to it; a link
to a figure that does not exist stays as written and fails the strict build.
"""

from __future__ import annotations

import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "benchmarks" / "results"
SERVED = "results-figures"
SKIPPED_FOLDERS = {"runs", "unfinished"}
_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+\.png)(\))")


def on_files(files: Files, config) -> Files:
    for path in sorted(RESULTS.rglob("*.png")):
        relative = path.relative_to(RESULTS)
        if SKIPPED_FOLDERS & set(relative.parts[:-1]):
            continue
        files.append(File.generated(config, f"{SERVED}/{relative.as_posix()}", abs_src_path=str(path)))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    page_dir = posixpath.dirname(page.file.src_uri)

    def serve(match: re.Match[str]) -> str:
        repo_path = posixpath.normpath(posixpath.join("docs", page_dir, match.group(2)))
        if not repo_path.startswith("benchmarks/results/"):
            return match.group(0)
        served = f"{SERVED}/{repo_path.removeprefix('benchmarks/results/')}"
        if files.get_file_from_path(served) is None:
            return match.group(0)
        return match.group(1) + posixpath.relpath(served, page_dir or ".") + match.group(3)

    return _LINK.sub(serve, markdown)
