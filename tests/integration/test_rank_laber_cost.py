"""scripts/benchmarks/rank_laber_cost.py (issue #49, docs/results.md section 9h) at a toy size: each
scheme's trainer holds the filled memory, re-sorted, and the results file holds one row per scheme
with the machine and the load average."""

from __future__ import annotations

import json
import sys

import pytest
import torch

from tests.integration.helpers import load_script


def _module():
    return load_script("benchmarks/rank_laber_cost.py")


def test_results_file(tmp_path, monkeypatch):
    bench = _module()
    out = tmp_path / "cost.json"
    argv = ["rank_laber_cost.py", "--capacity", "2000", "--rounds", "2", "--calls", "2", "--warmup", "1"]
    monkeypatch.setattr(sys, "argv", [*argv, "--extra", "compile.compile=false", "--out", str(out)])
    bench.main()
    results = json.loads(out.read_text())
    assert [r["scheme"] for r in results["rows"]] == ["per_rank", "laber_rank", "laber_rank_nowrite"]
    assert results["rows"][0]["ratio_to_per_rank"] == pytest.approx(1.0)
    assert all(r["step_us"] > 0 and len(r["rounds_us"]) == 2 for r in results["rows"])
    assert results["environment"]["versions"]["torch"]
    assert results["settings"]["extra"] == ["compile.compile=false"]


def test_capacity_must_be_a_multiple_of_the_collected_transitions(monkeypatch):
    bench = _module()
    monkeypatch.setattr(sys, "argv", ["rank_laber_cost.py", "--capacity", "1500"])
    with pytest.raises(SystemExit):
        bench.main()


def test_the_memory_is_filled_with_the_stored_errors_and_re_sorted(tmp_path):
    import numpy as np

    from torchrl_impper.train import compose_job
    from torchrl_impper.trainers.run import Run

    bench = _module()
    run = Run(compose_job(["replay=laber_rank", "replay.capacity=2000", "compile.compile=false"]), tmp_path)
    try:
        data = bench.collected(run, bench.COLLECTED)
        assert len(data) == bench.COLLECTED and "observation" in data.keys()
        errors = torch.rand(2000, dtype=torch.float64)
        bench.filled(run, data, 2000, errors)
        assert len(run.replay) == 2000
        np.testing.assert_array_equal(run.replay.sampler.stored_keys(), errors.numpy())
        ranks = np.empty(2000, dtype=np.int64)
        ranks[np.argsort(-errors.numpy(), kind="stable")] = np.arange(1, 2001)
        np.testing.assert_array_equal(run.replay.sampler.ranks(), ranks)
    finally:
        run.close()


@pytest.mark.parametrize("compiled", [True, False])
def test_a_compiled_trainer_draws_with_its_steps_compiled_td_error(compiled, tmp_path):
    """build() hands a LaBER schedule the fused step's compiled td_error when the run compiles,
    the loss's eager one when it does not; the first steps run either way."""
    from torchrl_impper.train import compose_job
    from torchrl_impper.trainers.run import Run

    bench = _module()
    overrides = ["replay=laber_rank", "replay.capacity=2000", f"compile.compile={str(compiled).lower()}"]
    run = Run(compose_job(overrides), tmp_path)
    try:
        td_error_fn = run.replay.sampler.priority_fn.args[1]
        assert td_error_fn == (run.update.td_error if compiled else run.agent.loss.td_error)
        bench.filled(run, bench.collected(run, bench.COLLECTED), 2000, torch.rand(2000, dtype=torch.float64))
        for _ in range(3):
            run.train_step()
        if compiled:
            assert run.update.fresh_keys is not None  # the candidates' pass ran compiled
    finally:
        run.close()
