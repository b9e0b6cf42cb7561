"""`maisac plot-sweep`: a sweep's and a robustness study's table as a figure whose numbers (the CSV
beside it) are the tables' means and standard errors over seeds, computed here independently;
bad input one line, exit status 2, nothing written."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from matplotlib.image import imread

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from maisac_ros.studies.executor import ExecutionSpec
from maisac_ros.studies.impairments import parse_impairments
from maisac_ros.studies.robustness import plan_robustness, run_robustness
from maisac_ros.studies.sweep import parse_grid, plan_sweep, run_sweep

SMALL = {
    'optimizer.stage_iterations': {'mws': 1, 'hc': 1, 'edd': 1, 'bcp': 1},
    'optimizer.random_starts': 1,
    'optimizer.beam.powell_maxiter': 2,
    'evaluation.trials_per_point': 3,
}
SERIAL = ExecutionSpec(workers=1)


@pytest.fixture(scope='module')
def sweep_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp('sweep')
    base = load_config(overrides=SMALL)
    plan = plan_sweep(base, parse_grid(['scenario.p_sen=0.15,0.2', 'rho=0.4,0.6'], base), (0, 1, 2), ('b1', 'b3'))
    run_sweep(plan, out, SERIAL, quiet=True)
    return out


@pytest.fixture(scope='module')
def study_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp('study')
    strengths = {'csi_error': (0.0, 0.5, 1.0), 'eve_cfo': (0.0, 300.0)}
    plan = plan_robustness(
        load_config(overrides=SMALL), parse_impairments('csi_error,eve_cfo'), strengths, ('b1', 'b3'), (0, 1, 2), 0.5, 3
    )
    run_robustness(plan, out, SERIAL, quiet=True)
    return out


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def read_csv(path):
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))


def test_a_sweep_drawn_with_its_means_over_seeds(sweep_dir, tmp_path, capsys):
    figure = tmp_path / 'fig' / 'dummy.png'
    code, out, err = run(
        capsys,
        'plot-sweep',
        str(sweep_dir),
        '--x',
        'rho',
        '--y',
        'p_eve_dummy,psi_eve',
        '--where',
        'scenario.p_sen=0.2',
        '-o',
        str(figure),
    )
    assert code == 0, err
    assert '4 points (2 lines)' in out
    image = imread(figure)
    assert image.shape[0] > 300 and image.shape[1] > 600
    drawn = read_csv(figure.with_suffix('.csv'))
    rows = json.loads((sweep_dir / 'results.json').read_text())
    assert [(d['scheme'], float(d['rho'])) for d in drawn] == [(s, r) for s in ('b1', 'b3') for r in (0.4, 0.6)]
    for d in drawn:
        group = [r for r in rows if (r['scheme'], r['rho'], r['scenario.p_sen']) == (d['scheme'], float(d['rho']), 0.2)]
        assert int(d['seeds']) == len(group) == 3
        p = np.array([g['p_eve_dummy'] for g in group])
        p_se = np.array([g['p_eve_dummy_se'] for g in group])
        assert float(d['p_eve_dummy']) == pytest.approx(p.mean())
        # one Monte-Carlo stream for every seed of a sweep: the trials' se does not average out
        assert float(d['p_eve_dummy_se']) == pytest.approx(max(p.std(ddof=1) / np.sqrt(3), p_se.mean()))
        psi = np.array([g['psi_eve'] for g in group])
        assert float(d['psi_eve']) == pytest.approx(psi.mean())
        assert float(d['psi_eve_se']) == pytest.approx(psi.std(ddof=1) / np.sqrt(3))


def test_a_robustness_study_drawn_equals_its_summary(study_dir, capsys):
    code, _out, err = run(
        capsys, 'plot-sweep', str(study_dir), '--x', 'strength', '--y', 'p_eve_true,min_sinr_dl',
        '--where', 'impairment=csi_error',
    )  # fmt: skip
    assert code == 0, err
    drawn = read_csv(study_dir / 'plot_strength.csv')
    summary = read_csv(study_dir / 'robustness.csv')
    mine = [s for s in summary if s['impairment'] == 'csi_error']
    assert len(drawn) == len(mine) == 6
    for d, s in zip(sorted(drawn, key=lambda r: (r['scheme'], float(r['strength']))),
                    sorted(mine, key=lambda r: (r['scheme'], float(r['strength']))), strict=True):  # fmt: skip
        assert (d['scheme'], float(d['strength']), d['seeds']) == (s['scheme'], float(s['strength']), s['seeds'])
        for key in ('p_eve_true', 'p_eve_true_se', 'min_sinr_dl', 'min_sinr_dl_se'):
            assert float(d[key]) == pytest.approx(float(s[key]), rel=1e-12, abs=1e-15), key
    assert (study_dir / 'plot_strength.png').is_file()


@pytest.mark.parametrize(
    'args,needles',
    [
        (['--x', 'rhoo', '--y', 'p_eve_dummy'], ['--x', 'a column of the table', "'rhoo'"]),
        (['--x', 'rho', '--y', 'p_eve_dumy'], ['--y', "'p_eve_dumy'"]),
        (['--x', 'rho', '--y', 'design'], ['--y', 'numbers']),
        (['--x', 'rho', '--y', 'p_eve_dummy'], ['--where scenario.p_sen', 'one value', '--where scenario.p_sen=V']),
        (['--x', 'rho', '--y', 'p_eve_dummy', '--hue', 'colour'], ['--hue']),
        (['--x', 'rho', '--y', 'p_eve_dummy', '--where', 'scenario.p_sen=0.3'], ['--where scenario.p_sen', '0.15']),
        (['--x', 'rho', '--y', 'p_eve_dummy', '--where', 'p_sen'], ['--where', 'KEY=VALUE']),
        (['--x', 'rho', '--y', 'p_eve_dummy', '-o', 'out.txt'], ['--output', '.png']),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(sweep_dir, capsys, args, needles):
    before = sorted(p.name for p in sweep_dir.iterdir())
    code, _out, err = run(capsys, 'plot-sweep', str(sweep_dir), *args)
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('maisac plot-sweep: error:') and 'Traceback' not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert sorted(p.name for p in sweep_dir.iterdir()) == before


def test_a_folder_that_is_no_sweep(tmp_path, capsys):
    code, _, err = run(capsys, 'plot-sweep', str(tmp_path), '--x', 'rho', '--y', 'p_eve_dummy')
    assert code == 2 and 'DIR: must be a sweep or robustness output folder' in err
    code, _, err = run(capsys, 'plot-sweep', str(tmp_path / 'missing'), '--x', 'rho', '--y', 'p_eve_dummy')
    assert code == 2 and 'an existing folder' in err
