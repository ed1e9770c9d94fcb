"""Benchmark scripts print only unless asked to record: docs/benchmarks.md is tracked."""

import importlib

import pytest

from benchmarks.report import append_table


def test_append_table_writes_only_when_asked(tmp_path, capsys):
    target = tmp_path / "benchmarks.md"
    entry = append_table("t", ["envs", "rate"], [[4, 1234.5]], path=target)
    assert not target.exists() and "| 4 | 1,234 |" in entry
    append_table("t", ["envs", "rate"], [[4, 1234.5]], path=target, record=True)
    assert "| 4 | 1,234 |" in target.read_text()


@pytest.mark.parametrize("name", ["planning", "plan_demos", "rewards", "rl_toy", "sim", "viewer", "motion_coverage"])
def test_every_script_records_only_with_record(name):
    source = importlib.util.find_spec(f"benchmarks.{name}").origin
    text = open(source).read()
    assert '"--record", action="store_true"' in text and "--no-record" not in text and "record=args.record" in text
