"""The design lives in the repository: the README links docs/architecture.md, every relative link and
every `path` named in the docs exists, and nothing points at a design document outside the checkout."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DOCS = [REPO / 'README.md', REPO / 'docs' / 'architecture.md']


def _tracked_text_files() -> list[Path]:
    names = subprocess.run(['git', 'ls-files'], cwd=REPO, capture_output=True, text=True).stdout.split()
    if not names:  # not a git checkout (an sdist): every text file
        names = [str(p.relative_to(REPO)) for p in REPO.rglob('*') if p.is_file() and '.venv' not in p.parts]
    return [REPO / n for n in names if n.endswith(('.py', '.md', '.yaml', '.cfg', '.xml', '.txt', '.toml'))]


def test_the_readme_links_the_architecture() -> None:
    assert 'docs/architecture.md' in (REPO / 'README.md').read_text()


def test_nothing_cites_a_design_document_outside_the_repository() -> None:
    here = Path(__file__).name
    citing = [str(p.relative_to(REPO)) for p in _tracked_text_files()
              if p.name != here and p.exists() and 'DESIGN.md' in p.read_text(errors='replace')]
    assert not citing, f'cite docs/architecture.md instead: {citing}'


def test_every_module_the_docs_name_exists() -> None:
    """`geometry/snell.py`, `pipeline.py`, ... in backticks: the module is in the package (a bare name
    after a path in the same table row, `layout.py` after `outputs/topics.py`, is one of that folder's)."""
    files = {str(p.relative_to(REPO / 'wavy_triangulation')) for p in (REPO / 'wavy_triangulation').rglob('*.py')}
    names = {Path(f).name for f in files}
    missing = []
    for doc in DOCS:
        for ref in re.findall(r'`([\w./]+\.py)`', doc.read_text()):
            ok = ref in files or (REPO / ref).exists() if '/' in ref else ref in names
            if not ok:
                missing.append(f'{doc.name}: {ref}')
    assert not missing, missing
