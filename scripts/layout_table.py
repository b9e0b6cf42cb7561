"""The README's layout table, made from the code: each layer's row is its package's docstring (the
first sentence) and every module in it (a link whose title is the module docstring's first line),
in the order of tests/helpers/layers.py (which tests/unit/test_layers.py enforces); the tests/ row is the tiers of
tests/helpers/tiers.py. tests/unit/test_docs.py fails when README.md's table is not this one.

    .venv/bin/python scripts/layout_table.py            # print the table
    .venv/bin/python scripts/layout_table.py --write    # put it into README.md
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / 'maisac_ros'
README = REPO / 'README.md'
BEGIN = '<!-- layout table: made by scripts/layout_table.py --write from the docstrings; do not edit -->'
END = '<!-- end of the layout table -->'

#: The folders outside the package, as the table shows them (test_docs checks that every folder of
#: the repository is in the table).
OTHER_FOLDERS = {
    'msg_defs': 'the interface package `maisac_msgs` (its .msg files; `scripts/setup.sh` builds it into the venv)',
    'config': 'the YAML settings (`paper.yaml`, and files that extend it) and the Fast DDS profiles',
    'launch': 'the ROS 2 launch file (`ros2 launch maisac_ros emulator.launch.py`)',
    'benchmarks': 'the speed figures: each script prints its measurements (side-by-side ratios in one run)',
    'docs': 'the reference pages (the model, the ROS graph, bags, faults, sweeps, ...) and their figures',
    'examples': 'a detector plug-in package',
    'scripts': 'setup, the message build, the static checks, this table',
    'resource': "the package's ament index marker (colcon)",
}


def first_sentence(text: str) -> str:
    """The first sentence of a docstring's first paragraph, on one line (a full stop ends it when
    the paragraph ends or a capital letter follows: not in 'Fig. 2' or 'e.g. a')."""
    paragraph = ' '.join(text.strip().split('\n\n')[0].split())
    match = re.match(r'(.+?[.!?])(\s+(?=[A-Z])|$)', paragraph)
    return match.group(1) if match else paragraph


def _lower_first(text: str) -> str:
    """'Scenario and ...' -> 'scenario and ...'; an acronym ('DD-map', 'YAML') stays."""
    return text[:1].lower() + text[1:] if text[1:2].islower() else text


def docstring(path: Path) -> str:
    return ast.get_docstring(ast.parse(path.read_text(), str(path))) or ''


def layers() -> list[tuple[str, ...]]:
    """LAYERS of tests/helpers/layers.py (lowest first), read without importing it."""
    tree = ast.parse((REPO / 'tests' / 'helpers' / 'layers.py').read_text())
    for node in tree.body:
        target = (
            node.target
            if isinstance(node, ast.AnnAssign)
            else (node.targets[0] if isinstance(node, ast.Assign) else None)
        )
        if isinstance(target, ast.Name) and target.id == 'LAYERS':
            return [tuple(names) for names in ast.literal_eval(node.value)]
    raise SystemExit('tests/helpers/layers.py: no LAYERS')


def _cell(text: str) -> str:
    return text.replace('|', '\\|')


def module_link(path: Path) -> str:
    """[`name`](path "its docstring's first line")."""
    name = path.stem if path.name != '__init__.py' else path.parent.name
    title = first_sentence(docstring(path)).replace('"', "'")
    return f'[`{name}`]({path.relative_to(REPO).as_posix()} "{_cell(title)}")'


def rows() -> list[tuple[str, str, str]]:
    """(folder, what is in it, modules) per layer (lowest first), then the other folders."""
    out = []
    for names in layers():
        modules = [PACKAGE / f'{n}.py' for n in names if (PACKAGE / f'{n}.py').is_file()]
        packages = [PACKAGE / n for n in names if (PACKAGE / n / '__init__.py').is_file()]
        if modules:
            out.append(
                (
                    ', '.join(f'`maisac_ros/{m.name}`' for m in modules),
                    'the lowest layer: '
                    + '; '.join(_lower_first(first_sentence(docstring(m)).rstrip('.')) for m in modules),
                    ', '.join(module_link(m) for m in modules),
                )
            )
        for pkg in packages:
            members = sorted(p for p in pkg.glob('*.py') if p.name != '__init__.py')
            out.append(
                (
                    f'`maisac_ros/{pkg.name}/`',
                    first_sentence(docstring(pkg / '__init__.py')),
                    ', '.join(module_link(m) for m in members),
                )
            )
    sys.path.insert(0, str(REPO))
    from tests.helpers.tiers import TIERS

    tiers = '; '.join(f'`{name}/`: {text.rsplit(" (", 1)[0]}' for name, text in TIERS.items())
    out.append(
        (
            '`tests/`',
            f'pytest in four tiers, a folder each (its mark, [Tests](#tests)) - {tiers}',
            '`helpers/` (what several test modules share), '
            '`data/` (bags recorded by earlier versions, the stored regression values)',
        )
    )
    out += [(f'`{folder}/`', text, '') for folder, text in OTHER_FOLDERS.items()]
    return out


def table() -> str:
    lines = ['| folder (lowest layer first) | what is in it | modules |', '|---|---|---|']
    lines += [f'| {folder} | {_cell(what)} | {modules} |' for folder, what, modules in rows()]
    return '\n'.join(lines) + '\n'


def readme_table(text: str) -> str:
    """The table between the markers of README.md."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f'README.md: no layout table markers ({BEGIN!r} ... {END!r})')
    return text.split(BEGIN, 1)[1].split(END, 1)[0].strip('\n') + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--write', action='store_true', help='put the table into README.md')
    args = parser.parse_args(argv)
    new = table()
    if not args.write:
        print(new, end='')
        return 0
    text = README.read_text()
    old = readme_table(text)
    README.write_text(text.replace(old, new, 1))
    print('README.md: layout table ' + ('unchanged' if old == new else 'rewritten'))
    return 0


if __name__ == '__main__':
    sys.exit(main())
