"""Runs the whole test suite against a given set of dependency versions, in a fresh venv.

The venv gets this checkout (``pip install -e ".[dev]"``) together with the requirements given,
resolved in one pip call, so the set is whatever pip picks within pyproject.toml's ranges:

    python scripts/tools/compat_check.py                                   # the newest set the ranges allow
    python scripts/tools/compat_check.py -c constraints.txt                # the pinned set (CI's)
    python scripts/tools/compat_check.py torch==2.15.0 torchrl==0.15.0 tensordict==0.15.7 torchvision==0.29.2

It writes ``results/compat/<name>.json``: the versions pip installed, pytest's counts, the
date, the machine and the command, for the table in docs/compatibility.md. The machine's own pip
configuration applies (here it caps torch at 2.14.1, so a 0.15 set cannot install on this
machine; the table says where each row was measured).
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from torchrl_impper.analysis import environment

ROOT = Path(__file__).resolve().parents[2]
REPORTED = ("torch", "torchvision", "torchrl", "tensordict", "gymnasium", "hydra-core", "numpy")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("requirements", nargs="*", help="pip requirement specifiers, e.g. torchrl==0.15.0")
    parser.add_argument("-c", "--constraints", type=Path, help="a pip constraints file")
    parser.add_argument("--name", help="results file name (default: from the requirements)")
    parser.add_argument("--venv", type=Path, help="where to make the venv (default: a temporary folder)")
    args = parser.parse_args()
    name = args.name or ("_".join(args.requirements) or (args.constraints or Path("newest")).stem)
    with tempfile.TemporaryDirectory() as tmp:
        venv = args.venv or Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        python = str(venv / "bin" / "python")
        install = [python, "-m", "pip", "install", "-e", f"{ROOT}[dev]", *args.requirements]
        if args.constraints:
            install += ["-c", str(args.constraints)]
        subprocess.run(install, check=True)
        versions = {
            package: subprocess.run(
                [python, "-c", f"from importlib.metadata import version; print(version({package!r}))"],
                capture_output=True,
                text=True,
            ).stdout.strip()
            for package in REPORTED
        }
        suite = subprocess.run(
            [python, "-m", "pytest", "-p", "no:cacheprovider"], cwd=ROOT, capture_output=True, text=True
        )
    summary = suite.stdout.strip().splitlines()[-1] if suite.stdout.strip() else ""
    counts = {kind: int(n) for n, kind in re.findall(r"(\d+) (passed|failed|skipped|errors?)", summary)}
    results = {
        "environment": environment(),
        "command": " ".join(["python", *sys.argv]),
        "installed": versions,
        "pytest_exit_code": suite.returncode,
        "summary": summary,
        "counts": counts,
        "failures": re.findall(r"^FAILED (\S+)", suite.stdout, re.M),
    }
    out = ROOT / "results" / "compat" / f"{re.sub(r'[^A-Za-z0-9_.=-]', '_', name)}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(json.dumps({"installed": versions, "summary": summary}, indent=1))
    sys.exit(suite.returncode)


if __name__ == "__main__":
    main()
