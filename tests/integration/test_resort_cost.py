"""scripts/benchmarks/resort_cost.py (issue #49, docs/results.md section 9f) at toy sizes: the
exact-order sampler re-sorts after every update, the lazy one never in the timed blocks, and the
results file holds the machine, the load average and one row per (N, B)."""

from __future__ import annotations

import json
import sys

import torch

from tests.integration.helpers import load_script


def _module():
    return load_script("benchmarks/resort_cost.py")


def test_exact_resorts_every_update_and_lazy_never():
    bench = _module()
    errors = torch.rand(200, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
    priority = torch.rand(8, dtype=torch.float64)
    assert bench.resorts_per_step(bench.buffer(200, errors, bench.EXACT), 8, priority) == 1.0
    assert bench.resorts_per_step(bench.buffer(200, errors, bench.NEVER), 8, priority) == 0.0
    lazy = bench.buffer(200, errors, 1.0)  # the default: 200 writes between re-sorts, 8 a step
    assert bench.resorts_per_step(lazy, 8, priority, steps=25) == 1 / 25


def test_results_file(tmp_path, monkeypatch):
    bench = _module()
    out = tmp_path / "resort_cost.json"
    argv = ["resort_cost.py", "--sizes", "100", "300", "--batch-sizes", "8", "--rounds", "2"]
    monkeypatch.setattr(sys, "argv", [*argv, "--lazy-calls", "3", "--exact-budget", "10", "--out", str(out)])
    bench.main()
    results = json.loads(out.read_text())
    assert [(r["N"], r["B"]) for r in results["rows"]] == [(100, 8), (300, 8)]
    assert all(r["exact_us"] > 0 and r["resort_us"] > 0 for r in results["rows"])
    assert len(results["load_average_per_round"]) == 3
    assert results["environment"]["versions"]["torch"]
    assert results["resort_checks"]["100:8"] == {
        "lazy_resorts_per_update": 0.0,
        "exact_resorts_per_update": 1.0,
    }
