"""Is a refactor bit-identical? Compares two checkouts (say the commit before and the change) on
what a run computes:

* ``configs``: the resolved config of every preset combination (each env with each replay
  scheme, each algorithm, each experiment with each scheme, ``debug=smoke`` with each scheme on
  CartPole and Pong), composed by each checkout's own code;
* ``runs``: ``debug=smoke`` runs of every replay scheme, of DDPG, TD3 and SAC, of MinAtar and of
  n-step returns, each run by each checkout; every logged metric but the measurements of the
  machine (``time/``, ``memory/``) must be equal, value for value.

Each checkout runs in its own subprocess with ``PYTHONPATH=<checkout>``, so the code compared is
the checkout's even where the package is installed from elsewhere. Prints one line per
difference and exits 1 if there is any.

    git worktree add /tmp/before HEAD~3
    python scripts/tools/refactor_check.py /tmp/before . --parts configs runs
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

COMPOSE = r"""
import json, sys
from omegaconf import OmegaConf
from tests.integration.helpers import CONFIGS, compose_config
groups = {g.name: sorted(p.stem for p in g.glob("*.yaml") if p.stem != "base")
          for g in CONFIGS.iterdir() if g.is_dir() and g.name != "hydra"}
def algo_for(env):
    return "ddpg" if OmegaConf.load(CONFIGS / "env" / f"{env}.yaml").kind == "mujoco" else "dqn"
combos = [[f"env={e}", f"algo={algo_for(e)}", f"replay={r}"] for e in groups["env"] for r in groups["replay"]]
combos += [[f"algo={a}"] + ([] if a == "dqn" else ["env=hopper"]) for a in groups["algo"]]
combos += [[f"experiment={x}", f"replay={r}"] + (["env=hopper"] if x.startswith("paper_mujoco") else [])
           for x in groups["experiment"] for r in groups["replay"]]
combos += [["debug=smoke", f"replay={r}", *env] for r in groups["replay"] for env in ([], ["env=pong"])]
out = {}
for combo in combos:
    try:
        out[" ".join(combo)] = OmegaConf.to_container(compose_config(*combo), resolve=True)
    except Exception as err:
        out[" ".join(combo)] = f"{type(err).__name__}: {err}"
json.dump(out, open(sys.argv[1], "w"), sort_keys=True, default=str)
"""
RUNS = [
    *([f"replay={r}"] for r in ("uniform", "per", "oracle", "impper", "impper_sn", "laber")),
    *([f"replay={r}"] for r in ("per_rank", "impper_rank", "oracle_rank")),
    *(["algo=" + a, "env=inverted_pendulum", "replay=impper"] for a in ("ddpg", "td3", "sac")),
    ["env=minatar_breakout", "replay=impper"],
    ["replay=impper", "replay.n_steps=3"],
]
MEASURED = ("time/", "memory/")


def _run(checkout: Path, args: list[str], **kwargs) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    return subprocess.run(args, cwd=checkout, env=env, capture_output=True, text=True, **kwargs)


def _differences(before, after, path=()) -> list[str]:
    if isinstance(before, dict) and isinstance(after, dict):
        keys = sorted(set(before) | set(after), key=str)
        return [
            d
            for k in keys
            for d in _differences(before.get(k, "<absent>"), after.get(k, "<absent>"), (*path, k))
        ]
    return [] if before == after else [f"{'.'.join(map(str, path))}: {before!r} -> {after!r}"]


def compare_configs(before: Path, after: Path, tmp: Path) -> list[str]:
    resolved = []
    for checkout in (before, after):
        out = tmp / f"configs_{len(resolved)}.json"
        proc = _run(checkout, [sys.executable, "-c", COMPOSE, str(out)])
        if proc.returncode:
            raise RuntimeError(f"{checkout}: composing failed\n{proc.stderr[-3000:]}")
        resolved.append(json.loads(out.read_text()))
    print(f"configs: {len(resolved[0])} preset combinations composed by each checkout")
    return [
        f"config [{combo}] {d}"
        for combo in resolved[0]
        for d in _differences(resolved[0][combo], resolved[1].get(combo))
    ]


def _metrics(run_dir: Path) -> dict[str, str]:
    root = run_dir / "logs"
    return {
        str(p.relative_to(root)): p.read_text()
        for p in sorted(root.rglob("*.csv"))
        if not any(f"/{m}" in f"/{p.relative_to(root)}" for m in MEASURED)
    }


def compare_runs(before: Path, after: Path, tmp: Path) -> list[str]:
    found = []
    for overrides in RUNS:
        name = "_".join(overrides).replace("=", "-")
        metrics = []
        for index, checkout in enumerate((before, after)):
            run_dir = tmp / f"run_{index}" / name
            args = [
                sys.executable,
                "-m",
                "torchrl_impper.train",
                "debug=smoke",
                *overrides,
                f"hydra.run.dir={run_dir}",
            ]
            proc = _run(checkout, args, timeout=900)
            if proc.returncode:
                raise RuntimeError(f"{checkout}: {' '.join(overrides)} failed\n{proc.stderr[-3000:]}")
            metrics.append(_metrics(run_dir))
        differ = sorted(
            k for k in set(metrics[0]) | set(metrics[1]) if metrics[0].get(k) != metrics[1].get(k)
        )
        print(f"runs: {' '.join(overrides)}: {len(metrics[0])} metric files, {len(differ)} differ")
        found += [f"run [{' '.join(overrides)}] {key} differs" for key in differ]
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="a checkout (e.g. a git worktree of the base commit)")
    parser.add_argument("after", type=Path)
    parser.add_argument("--parts", nargs="+", choices=("configs", "runs"), default=["configs", "runs"])
    args = parser.parse_args()
    before, after = args.before.resolve(), args.after.resolve()
    with tempfile.TemporaryDirectory() as tmp:
        found = []
        if "configs" in args.parts:
            found += compare_configs(before, after, Path(tmp))
        if "runs" in args.parts:
            found += compare_runs(before, after, Path(tmp))
    print("\n".join(found) if found else "identical")
    sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
