"""The README's pipeline example runs as written."""

from __future__ import annotations

import math
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def readme_block(heading: str) -> str:
    section = README.read_text().split(f"## {heading}", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_own_pipeline_example_runs(capsys):
    namespace: dict = {}
    exec(compile(readme_block("Use it in your own TorchRL pipeline"), "README.md", "exec"), namespace)
    out = namespace["out"]
    assert math.isfinite(float(out["loss"]))
    assert 0 < float(out["w_mean"]) <= 32**0.5
    assert namespace["replay"].sampler.fallback is None
    assert namespace["replay"].writer.clock == 1000
