"""`maisac optimize` with the paper's full budget (Table I): its random starts run in worker
processes (a process pool), and the design it writes is feasible and deceives Eve. (Reduced
budgets, in this process: tests/unit/test_optimizer.py.)"""

from __future__ import annotations

from maisac_ros.commands.main import main
from maisac_ros.config import load_config
from tests.helpers.feasible import assert_feasible_from_file


def test_full_budget_proposed_design_is_feasible_and_deceives(tmp_path):
    config = load_config()
    out = tmp_path / 'proposed.npz'
    assert main(['optimize', '--rho', '0.5', '-o', str(out), '--quiet']) == 0
    d = assert_feasible_from_file(out, config)
    assert d.metrics['psi_eve'] > 0 and d.metrics['delta_dom'] > 0  # Eve's dummy beats her true bin
