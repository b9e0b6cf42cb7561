"""The launchers' estimate of the first design: what the optimizer records, read back and said."""

from __future__ import annotations

import json

import pytest

from maisac_ros.storage import design_times
from maisac_ros.storage.design_times import DesignTime, design_time_text, last_design_time, record_design_time


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    return tmp_path / 'maisac_ros' / 'design_times.json'


def test_recorded_times_read_back(cache):
    record_design_time('k', 467.25, 15.5)
    assert last_design_time('k') == DesignTime(467.25, 15.5)
    assert json.loads(cache.read_text())['k']['cpu_seconds'] == 15.5
    assert last_design_time('other') is None


def test_an_entry_without_cpu_time_still_reads(cache):
    cache.parent.mkdir(parents=True)
    cache.write_text(json.dumps({'k': {'seconds': 12.0, 'when': '2026-12-01T00:00:00'}}))
    assert last_design_time('k') == DesignTime(12.0, None)
    assert design_time_text(last_design_time('k')) == 'the last one on this machine took 12 s'


@pytest.mark.parametrize('text', ['{not json', '[1, 2]', '{"k": 3}', '{"k": {"seconds": "x"}}'])
def test_a_damaged_file_counts_as_empty(cache, text):
    cache.parent.mkdir(parents=True)
    cache.write_text(text)
    assert last_design_time('k') is None


def test_a_design_measured_on_a_busy_host_says_so():
    # 15 s of CPU in 467 s of wall time: a 0.03-CPU share, the polluted estimate users saw.
    busy = design_time_text(DesignTime(467.0, 15.0))
    assert busy == 'the last one on this machine took 467 s (15 s of CPU: the host was busy then)'
    # On a free core the design gets about one CPU (more with BLAS threads): nothing to add.
    for cpu in (12.0, 15.0, 30.0):
        assert design_time_text(DesignTime(15.0, cpu)) == 'the last one on this machine took 15 s'
    assert design_time_text(None) == 'no earlier one measured on this machine'


def test_the_file_keeps_only_the_latest_entries(cache, monkeypatch):
    monkeypatch.setattr(design_times, '_KEEP', 3)
    clock = iter(f'2026-12-24T00:00:0{i}' for i in range(10))
    monkeypatch.setattr(design_times.time, 'strftime', lambda fmt: next(clock))
    for i in range(5):
        record_design_time(f'k{i}', float(i))
    assert sorted(json.loads(cache.read_text())) == ['k2', 'k3', 'k4']
