"""The docs cannot drift from the code: README.md's layout table is the one scripts/layout_table.py
makes from the docstrings (every layer, every module, every folder of the repository), and every
test file the docs name exists."""

from __future__ import annotations

import fnmatch
import importlib.util
import re

from maisac_ros.resources import project_root

REPO = project_root()


def _layout_table():
    spec = importlib.util.spec_from_file_location('layout_table', REPO / 'scripts' / 'layout_table.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_layout_table_is_made_from_the_docstrings():
    lt = _layout_table()
    assert lt.readme_table((REPO / 'README.md').read_text()) == lt.table(), (
        'README.md: the layout table is not the one the docstrings make: run '
        '.venv/bin/python scripts/layout_table.py --write'
    )


def test_the_table_has_every_module_and_every_folder():
    lt = _layout_table()
    text = lt.table()
    modules = [p for p in (REPO / 'maisac_ros').rglob('*.py') if p.name != '__init__.py']
    missing = [str(p.relative_to(REPO)) for p in modules if f']({p.relative_to(REPO).as_posix()} "' not in text]
    assert not missing, missing
    # every package of maisac_ros is a layer of its own row
    packages = sorted(p.parent.name for p in (REPO / 'maisac_ros').glob('*/__init__.py'))
    assert all(f'| `maisac_ros/{name}/` |' in text for name in packages), packages
    # every folder of the repository (not a hidden one, nor one .gitignore names)
    ignored = [line.strip().strip('/') for line in (REPO / '.gitignore').read_text().splitlines() if line.strip()]
    folders = sorted(
        p.name
        for p in REPO.iterdir()
        if p.is_dir() and not p.name.startswith('.') and not any(fnmatch.fnmatch(p.name, g) for g in ignored)
    )
    assert [f for f in folders if f != 'maisac_ros' and f'| `{f}/` |' not in text] == []


def test_first_sentence_ends_at_a_full_stop_before_a_capital():
    lt = _layout_table()
    assert lt.first_sentence("Reproduce the paper's Fig. 2 and Fig. 3: designs. More here.") == (
        "Reproduce the paper's Fig. 2 and Fig. 3: designs."
    )
    assert lt.first_sentence('One line\nover two.\n\nA second paragraph.') == 'One line over two.'
    assert lt.first_sentence('e.g. a thing. And more') == 'e.g. a thing.'


def test_every_test_file_the_docs_name_exists():
    docs = [REPO / 'README.md', *(REPO / 'docs').glob('*.md'), *REPO.glob('*/README.md'), *REPO.glob('*/*/README.md')]
    sources = [*(REPO / 'tests').rglob('*.py'), *(REPO / 'benchmarks').glob('*.py'), *(REPO / 'scripts').glob('*')]
    named = {}
    for path in docs + sources:
        for name in re.findall(r'\btests/[\w/]+\.py\b', path.read_text(errors='replace')):
            named.setdefault(name, path.relative_to(REPO))
    missing = {n: str(where) for n, where in named.items() if not (REPO / n).is_file()}
    assert len(named) > 30 and not missing, missing
