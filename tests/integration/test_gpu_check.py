"""``scripts/benchmarks/gpu_check.sh``: fails fast without CUDA; its CPU dry run writes the whole
results file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "benchmarks" / "gpu_check.sh"


def gpu_check(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHON": sys.executable}  # this interpreter, not python from PATH
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_without_cuda_it_stops_at_once_and_writes_nothing(tmp_path):
    proc = gpu_check("--out", str(tmp_path / "results.json"), timeout=60)
    assert proc.returncode == 2
    assert "CUDA is not available here" in proc.stderr and "--device cpu --quick" in proc.stderr
    assert not (tmp_path / "results.json").exists()


@pytest.mark.slow
def test_the_cpu_dry_run_writes_tests_timing_and_sweep_throughput(tmp_path):
    out = tmp_path / "results.json"
    proc = gpu_check("--device", "cpu", "--quick", "--task", "cartpole", "--out", str(out))
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads(out.read_text())
    assert report["failed"] == [] and report["device"]["name"] == "cpu"
    counts = report["tests"]["counts"]
    assert counts["tests"] >= 5 and counts["failures"] == counts["errors"] == counts["skipped"] == 0
    kinds = report["timing"]["per_kind"]["cartpole:32"]
    assert set(kinds) == {"per", "native_per", "impper", "impper+sweep"}
    assert all(row["iterations_per_second"] > 0 for row in kinds.values())
    assert kinds["native_per"]["ratio_to_native_per"] == 1.0
    assert set(report["sweep_throughput"]) == {f"cartpole:32 f={f}" for f in ("1", "0.3", "0.1")}
    assert all(row["items_per_second"] > 0 for row in report["sweep_throughput"].values())
