"""The monitor's summary of the DL users (`nodes.monitor.summarise`) and the demo's table of it
(`commands.emulator.summary_table`): the measured SINR over the CPIs with its standard error
beside the design's mean per-pulse SINR, in columns that stay apart for long detector names;
LinkReports without the design's mean (older nodes, old bags) give the measured figures alone."""

from __future__ import annotations

import numpy as np

from maisac_ros.commands.emulator import summary_table
from maisac_ros.nodes.monitor import summarise

DETECTORS = ['paper', 'peak_to_median', 'a_very_long_detector_name']


def rows(measured, design_mean, design_min=(0.1, 0.1), se=(0.01, 0.02)):
    out = {}
    for k, (m, d) in enumerate(zip(measured, design_mean, strict=True)):
        out[k] = {
            'eve': {det: {'outcome': 'dummy', 'complete': True} for det in DETECTORS},
            'bs': {'detected': True},
            'sinr_dl': list(m),
            'sinr_dl_se': list(se),
            'sinr_dl_min_pulse': [x / 2 for x in m],
            'sinr_dl_design': list(design_min),
            'sinr_dl_design_mean': list(d),
            'design_id': 'proposed-0123456789ab',
        }
    return out


def test_summary_gives_the_measured_mean_its_se_and_the_design_mean():
    measured = np.array([[0.60, 0.31], [0.63, 0.30], [0.58, 0.33]])
    design = np.array([[0.61, 0.31], [0.61, 0.31], [0.61, 0.31]])
    per_cpi = rows(measured.tolist(), design.tolist())
    per_cpi[3] = {**per_cpi[2], 'sinr_dl': [], 'sinr_dl_se': []}  # a CPI without a measurement: left out
    ue = summarise(per_cpi, {}, DETECTORS)['ue']
    gap = measured - design
    se = gap.std(axis=0, ddof=1) / np.sqrt(3)
    assert ue['cpis'] == 3
    np.testing.assert_allclose(ue['sinr_dl_mean'], measured.mean(axis=0))
    np.testing.assert_allclose(ue['sinr_dl_se'], se)
    np.testing.assert_allclose(ue['sinr_dl_design_mean'], [0.61, 0.31])
    np.testing.assert_allclose(ue['sinr_dl_z'], gap.mean(axis=0) / se)
    np.testing.assert_allclose(ue['sinr_dl_min_pulse_mean'], measured.mean(axis=0) / 2)
    assert ue['sinr_dl_design_min'] == [0.1, 0.1]


def test_reports_without_the_design_mean_give_the_measured_figures_alone():
    per_cpi = rows([[0.60, 0.31], [0.64, 0.29]], [[], []])
    ue = summarise(per_cpi, {}, DETECTORS)['ue']
    np.testing.assert_allclose(ue['sinr_dl_se'], np.std([[0.60, 0.31], [0.64, 0.29]], axis=0, ddof=1) / np.sqrt(2))
    assert ue['sinr_dl_design_mean'] == [] and ue['sinr_dl_z'] == []
    table = summary_table(summarise(per_cpi, {}, DETECTORS), {})
    assert 'n/a' in table


def test_the_table_shows_measured_and_design_side_by_side_and_keeps_columns_apart():
    measured = [[0.60, 0.31], [0.63, 0.30], [0.58, 0.33]]
    table = summary_table(summarise(rows(measured, [[0.61, 0.31]] * 3), {}, DETECTORS), {})
    lines = table.splitlines()
    user0 = next(line for line in lines if line.startswith('0 '))
    # mean ± se, the design's mean, (0.603 - 0.610) / 0.015 standard errors
    assert user0.split()[1:4] == ['0.603', '±', '0.015'] and '0.610' in user0 and '-0.5' in user0
    # every detector name is a word of its own in both headers (no 'paperpeak_to_median')
    eve_header = next(line for line in lines if line.startswith('Eve detector'))
    assert [line.split()[0] for line in lines[lines.index(eve_header) + 1 :][:3]] == DETECTORS
    assert eve_header.split()[:3] == ['Eve', 'detector', 'CPIs']
    cpi_header = next(line for line in lines if line.lstrip().startswith('CPI '))
    assert cpi_header.split()[2:6] == [*DETECTORS, 'BS']


def test_the_summary_counts_the_designs_in_force_and_their_changes():
    per_cpi = rows([[0.6, 0.3]] * 6, [[0.6, 0.3]] * 6)
    for k, design in enumerate(['d0', 'd0', 'd1', 'd2', 'd2', 'd0']):
        per_cpi[k]['design_id'] = design
    per_cpi[6] = {**per_cpi[5], 'design_id': ''}  # a CPI without a link report: no design named
    designs = summarise(per_cpi, {}, DETECTORS)['designs']
    assert (designs['in_force'], designs['changes']) == (3, 3)
    table = summary_table(summarise(per_cpi, {}, DETECTORS), {})
    assert 'designs in force: 3, the design changed 3 times between CPIs' in table
