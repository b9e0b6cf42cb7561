"""The rerun logger (`maisac_ros.viz.rerun`) on hand-made messages, and `maisac view`'s summary of
a stored bag: rclpy-style arrays, the objective recomputed from a design's surrogates, the printed
summary and how to open the .rrd, the world beside the design. (The .rrd of a whole run, read back:
tests/wire/test_viz.py.)"""

from __future__ import annotations

from types import SimpleNamespace as NS

import numpy as np
import pytest

from tests.helpers.rrd import read_rrd


def test_logger_accepts_rclpy_style_arrays():
    """rclpy gives array.array / numpy fields, mcap-ros2 gives lists: both are logged."""
    import array

    from maisac_ros.config import load_config
    from maisac_ros.viz.rerun import RerunLogger, make_recording

    hdr = NS(stamp=NS(sec=0, nanosec=1600))
    rec = make_recording(recording_id='mem')
    viz = RerunLogger(load_config(), rec)
    msg = NS(
        header=hdr,
        cpi=0,
        observer='bs',
        observer_index=0,
        delays=array.array('i', range(7)),
        dopplers_hz=np.linspace(-1875, 1875, 7),
        power=array.array('d', np.ones(49)),
    )
    assert viz.log_message('maisac_msgs/msg/DDMap', msg)
    assert not viz.log_message('std_msgs/msg/String', NS(data='x'))
    assert viz.stats.ignored == 1 and viz.stats.maps == {'bs': {0}}


def test_objective_recomputed_from_design_surrogates():
    """No 'objective' in metrics_json: Phi_BCP from the surrogates (the paper's BCP weights)."""
    import json

    from maisac_ros.config import load_config
    from maisac_ros.model.design import initial_design
    from maisac_ros.viz.rerun import RerunLogger, make_recording

    config = load_config()
    design = initial_design(config, rho=1.0, seed=3)
    m = design.metrics
    w = config.optimizer.weights
    by_hand = (
        w['lambda_wc'] * m['psi_eve']
        + w['lambda_bs_dom'] * m['xi_bs']
        - w['lambda_bs_peak'] * m['pi_bs']
        + w['lambda_bs_thr'] * m['theta_bs']
    )
    viz = RerunLogger(config, make_recording(recording_id='objective'))
    msg = NS(
        header=NS(stamp=NS(sec=0, nanosec=0)),
        valid_from_cpi=0,
        scheme='proposed',
        rho=1.0,
        metrics_json=json.dumps(m, default=float),
        n_pulses=0,
        n_tx=0,
        n_rx=0,
        tx_trajectory_m=[],
        rx_trajectory_m=[],
    )
    assert viz.log_message('maisac_msgs/msg/Design', msg)
    assert viz._design_metrics['objective'] == pytest.approx(by_hand, rel=1e-12)
    assert viz._design_metrics['psi_eve'] == pytest.approx(m['psi_eve'])
    msg.scheme = 'b1'  # no AO: no objective
    viz.log_message('maisac_msgs/msg/Design', msg)
    assert 'objective' not in viz._design_metrics


def test_view_prints_a_readable_summary_and_how_to_open_the_rrd(tmp_path, capsys, monkeypatch):
    """Issue 18: `view` printed Python dicts (`maps {'bs': 3, ...}`) and did not say how to open
    the .rrd. Now: words, and the viewer command (this venv's rerun, which rerun-sdk installs)."""
    import sys
    from pathlib import Path

    from maisac_ros.commands.main import main
    from maisac_ros.resources import project_root
    from maisac_ros.storage.reader import bag_topics

    bag = project_root() / 'tests' / 'data' / 'bag_before_run_id.mcap'
    monkeypatch.chdir(tmp_path)
    assert main(['view', str(bag), '-o', 'run.rrd', '--quiet']) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert not any('{' in line or '}' in line for line in lines), lines
    counts = bag_topics(bag)
    n_eve = counts['/maisac/eve/paper/dd_map']['count']
    assert lines[1] == f'  DD maps: BS {counts["/maisac/bs/dd_map"]["count"]}, Eve {n_eve}; decisions: ' + (
        f'BS {counts["/maisac/bs/detection"]["count"]}, Eve paper {counts["/maisac/eve/paper/detection"]["count"]}'
    )
    viewer = Path(sys.executable).parent / 'rerun'
    assert viewer.is_file()
    assert lines[-1] == f'wrote run.rrd; open it with: {viewer} run.rrd'


def test_world_beside_the_design_in_the_view(tmp_path):
    """Issue 19: the view shows the world next to the design's model - a table key by key (the
    impaired keys marked), the world's target where it really is, and the world's antenna
    positions (/maisac/world/ma_state) apart from the design's (/maisac/ma_state)."""
    from maisac_ros.config import load_config
    from maisac_ros.graph import topics
    from maisac_ros.viz.rerun import RerunLogger, make_recording, world_table

    ideal = world_table(load_config())
    assert 'is the design model' in ideal and '**' not in ideal.split('\n', 1)[1]
    config = load_config(overrides={'world.position_jitter_m': 0.001, 'world.target_offset_m': [0.2, -0.1, 0.0]})
    table = world_table(config)
    assert '(of the config this view loaded) differs in: target_offset_m, position_jitter_m' in table
    assert "| **antenna positions** | the design's | jitter σ 1 mm per pulse |" in table
    sc = config.scenario
    target = ', '.join(f'{v:g}' for v in sc.target_m + [0.2, -0.1, 0.0])
    assert f'| **target [m]** | [{", ".join(f"{v:g}" for v in sc.target_m)}] | [{target}] |' in table
    assert '| channels (CSI) | as believed | as believed |' in table  # not impaired: not marked

    rec = make_recording(recording_id='world')
    rec.save(str(tmp_path / 'world.rrd'))
    viz = RerunLogger(config, rec)
    design_tx, world_tx = np.zeros((sc.n_tx, 3)), np.full((sc.n_tx, 3), 0.001)
    rx = np.zeros((sc.n_rx, 3))

    def state(tx):
        return NS(header=NS(stamp=NS(sec=0, nanosec=0)), cpi=0, pulse=0, tx_positions_m=tx.ravel().tolist(),
                  rx_positions_m=rx.ravel().tolist())  # fmt: skip

    assert viz.log_message('maisac_msgs/msg/MAState', state(design_tx), topics.MA_STATE)
    assert viz.log_message('maisac_msgs/msg/MAState', state(world_tx), topics.WORLD_MA_STATE)
    rec.flush()
    rec.disconnect()
    rrd = read_rrd(tmp_path / 'world.rrd')
    [(_, doc)] = rrd['/world']
    assert doc['TextDocument:text'] == [table]
    [(_, tgt)] = [r for r in rrd['/scene/target_world'] if 'Points2D:positions' in r[1]]
    np.testing.assert_allclose(tgt['Points2D:positions'], [(sc.target_m + [0.2, -0.1, 0.0])[:2]], rtol=1e-6)
    for path, want in (('/antennas/tx', design_tx), ('/antennas/world_tx', world_tx)):
        [(cpi, cols)] = [r for r in rrd[path] if 'Points2D:positions' in r[1]]
        assert cpi == 0
        np.testing.assert_allclose(cols['Points2D:positions'], want[:, :2], rtol=1e-6)
