"""The studies' scheme variants: a replay config with overrides, run and reported under its own
name (docs/results.md section 9).

* ``per_rank_exact``: ``per_rank`` re-sorted after every update, the exact order of the stored
  errors at every draw (issue #49, section 9f). A re-sort runs once the priority writes since the
  last one reach ``resort_after x N``; a step writes B >= 1, so ``resort_after = 1e-9`` re-sorts
  after every step for N up to 1e9.
* ``laber_rank_nowrite``: rank-based LaBER without writing its candidates' fresh errors, the
  draw's effect alone (section 9h).
* ``per_rank_schaul``: rank-based PER at Schaul et al.'s own alpha 0.7 and beta 0.5 (their
  Table 3, rank-based; section 9h).
"""

from __future__ import annotations

EXACT_RESORT_AFTER = 1e-9
VARIANTS: dict[str, tuple[str, tuple[str, ...]]] = {
    "per_rank_exact": ("per_rank", (f"+replay.sampler.resort_after={EXACT_RESORT_AFTER}",)),
    "laber_rank_nowrite": ("laber_rank", ("replay.sampler.write_candidates=false",)),
    "per_rank_schaul": ("per_rank", ("replay.alpha=0.7", "replay.beta=0.5")),
}


def replay_overrides(scheme: str) -> list[str]:
    """The overrides that select ``scheme``: ``replay=<scheme>``, or a variant's replay and its
    own overrides."""
    replay, extra = VARIANTS.get(scheme, (scheme, ()))
    return [f"replay={replay}", *extra]
