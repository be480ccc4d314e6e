"""The GPU check of issue #13: three measurements on one CUDA device, one results file.

1. ``tests``: the tests that run on the device (``tests/unit/test_device.py``, marker ``device``:
   the loss wrapper, the sampler's batches, sweeps and a smoke run with the network on it), with
   ``IMPPER_TEST_DEVICE`` set to the device; counts from pytest's JUnit report.
2. ``timing``: PER, native PER and Imp-PER side by side in one process on the Pong Nature CNN
   (``scripts/benchmarks/loop_cost.py --device <device> --cases pong:32 --kinds per native_per impper``):
   iterations per second, the median per-round ratios, the sweep amortised per step.
3. ``sweep_throughput``: items per second of one sweep + refit of the memory at each
   ``--sweep-fractions`` value (from the same run: ``schedule.refit()`` timed apart).

Usage (``scripts/benchmarks/gpu_check.sh`` is this script with the checkout on ``PYTHONPATH``)::

    scripts/benchmarks/gpu_check.sh                                # CUDA; writes $OUT/gpu_check.json
    scripts/benchmarks/gpu_check.sh --out results.json --rounds 21 --updates 100
    scripts/benchmarks/gpu_check.sh --device cpu --quick --task cartpole --out /tmp/dry.json   # CPU dry run

Without CUDA, ``--device cuda`` stops at once with a message and exit status 2, writing nothing.
Each part runs in its own subprocess; one that fails is recorded (its exit status and output
tail) and the others still run; the exit status is 1 if any part failed.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ElementTree
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
TIMING_KINDS = ("per", "native_per", "impper")


class NoDevice(RuntimeError):
    """The requested device is not on this machine."""


def default_out() -> Path:
    out = os.environ.get("OUT")
    return Path(out) / "gpu_check.json" if out else Path("gpu_check.json")


def device_report(device: str) -> dict[str, Any]:
    """The device's name and memory; :class:`NoDevice` when it is not there."""
    import torch

    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise NoDevice(
                f"gpu_check: --device {device} but CUDA is not available here "
                f"(torch {torch.__version__}, torch.version.cuda={torch.version.cuda}); run it on a GPU "
                "machine, or use --device cpu --quick for a dry run of the script itself."
            )
        props = torch.cuda.get_device_properties(device)
        return {
            "device": device,
            "name": props.name,
            "memory_gib": round(props.total_memory / 2**30, 1),
            "cuda": torch.version.cuda,
            "torch": torch.__version__,
        }
    return {"device": device, "name": "cpu", "torch": torch.__version__}


def run_part(command: list[str], env: dict[str, str], timeout: float) -> dict[str, Any]:
    start = time.perf_counter()
    try:
        proc = subprocess.run(
            command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout, check=False
        )
        returncode, output = proc.returncode, proc.stdout + proc.stderr
    except subprocess.TimeoutExpired as err:
        returncode = "timeout"
        output = (err.stdout or b"").decode(errors="replace") + (err.stderr or b"").decode(errors="replace")
    return {
        "command": shlex.join(command),
        "returncode": returncode,
        "seconds": round(time.perf_counter() - start, 1),
        "output_tail": output[-3000:],
    }


def junit_counts(path: Path) -> dict[str, int]:
    """Totals of a pytest JUnit XML report (``tests``, ``failures``, ``errors``, ``skipped``)."""
    root = ElementTree.parse(path).getroot()
    suites = [root] if root.tag == "testsuite" else list(root)
    return {
        key: sum(int(suite.get(key, 0)) for suite in suites)
        for key in ("tests", "failures", "errors", "skipped")
    }


def timing_summary(results: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Iterations/s and ratios per kind, and the sweeps' throughput, from loop_cost.py's JSON."""
    timing, sweeps = {}, {}
    for case, summary in results["cases"].items():
        timing[case] = {
            kind: {
                key: row[key]
                for key in ("iterations_per_second", "ratio_to_per", "ratio_to_native_per", "sweep_fraction")
                if key in row
            }
            for kind, row in summary.items()
        }
        for fraction, sweep in summary.get("impper", {}).get("sweep", {}).items():
            sweeps[f"{case} f={fraction}"] = {
                key: sweep[key]
                for key in (
                    "items_per_second",
                    "swept_items",
                    "seconds",
                    "amortised_per_step",
                    "fraction_of_step",
                )
            }
    return timing, sweeps


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--out", type=Path, default=None, help="results file (default: $OUT/gpu_check.json)")
    parser.add_argument("--task", default="pong", choices=["pong", "cartpole"], help="the timing's task")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--fill", type=int, default=10_000, help="transitions in each memory")
    parser.add_argument("--sweep-fractions", nargs="+", type=float, default=[1.0, 0.3, 0.1])
    parser.add_argument("--sweep-repeats", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="tiny budgets: a dry run of the script itself")
    parser.add_argument("--timeout", type=float, default=1200, help="seconds per part")
    args = parser.parse_args()
    if args.quick:
        args.rounds, args.updates, args.fill, args.sweep_repeats = 1, 2, 300, 1
    out = args.out or default_out()
    started = time.perf_counter()
    try:
        device = device_report(args.device)
    except NoDevice as err:
        print(err, file=sys.stderr)
        return 2
    report: dict[str, Any] = {
        "device": device,
        "arguments": vars(args) | {"out": str(out)},
    }
    env = {
        **os.environ,
        "IMPPER_TEST_DEVICE": args.device,
        "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]),
    }

    with tempfile.TemporaryDirectory() as tmp:
        junit = Path(tmp) / "junit.xml"
        tests = run_part(
            [
                sys.executable,
                "-m",
                "pytest",
                "tests/unit/test_device.py",
                "-q",
                "-p",
                "no:cacheprovider",
                "-m",
                "device",
                f"--junitxml={junit}",
            ],
            env,
            args.timeout,
        )
        if junit.exists():
            tests["counts"] = junit_counts(junit)
        report["tests"] = tests

        loop_json = Path(tmp) / "loop_cost.json"
        timing = run_part(
            [
                sys.executable,
                "scripts/benchmarks/loop_cost.py",
                "--device",
                args.device,
                "--cases",
                f"{args.task}:32",
                "--kinds",
                *TIMING_KINDS,
                "--rounds",
                str(args.rounds),
                "--updates",
                str(args.updates),
                "--fill",
                str(args.fill),
                "--sweep-fractions",
                *map(str, args.sweep_fractions),
                "--sweep-repeats",
                str(args.sweep_repeats),
                "--out",
                str(loop_json),
            ],
            env,
            args.timeout,
        )
        if loop_json.exists():
            loop_results = json.loads(loop_json.read_text())
            timing["per_kind"], report["sweep_throughput"] = timing_summary(loop_results)
            timing["environment"] = loop_results["environment"]
        report["timing"] = timing

    parts = (report["tests"], report["timing"])
    failed = [p["command"] for p in parts if p["returncode"] != 0]
    counts = report["tests"].get("counts", {})
    if counts and counts["tests"] == counts["skipped"]:
        failed.append("every device test was skipped: the device was not usable from pytest")
    report["failed"] = failed
    report["wall_s"] = round(time.perf_counter() - started, 1)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=1) + "\n")
    print(json.dumps({k: report[k] for k in ("device", "failed", "wall_s")}, indent=1))
    print(f"wrote {out}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
