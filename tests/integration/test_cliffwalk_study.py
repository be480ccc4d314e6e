"""The Blind Cliffwalk study's summary (scripts/studies/cliffwalk_study.py) on hand-made runs: the rank
study's probabilities and verdict (docs/results.md section 9c), from the rule's definition."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.integration.helpers import load_script


@pytest.fixture(scope="module")
def study():
    return load_script("studies/cliffwalk_study.py")


def _runs(updates: dict[str, list[int]]) -> list[dict]:
    return [
        {"scheme": scheme, "n": 6, "seed": seed, "updates": u, "censored": False}
        for scheme, counts in updates.items()
        for seed, u in enumerate(counts)
    ]


def test_rank_study_counts_fewer_updates_as_better_and_applies_the_rule(study):
    # impper_rank needs fewer updates than per_rank on every pair of seeds: P = 1 and its CI
    # [1, 1] (every resample of all-ones averages 1); the oracle ties per_rank on every pair:
    # P = 0.5 (a tie counts a half); per_rank needs more updates than uniform on every pair: P = 0.
    row = study.summary(
        _runs(
            {
                "uniform": [100] * 6,
                "per_rank": [400, 500, 600, 700, 800, 900],
                "impper_rank": [100, 200, 300, 350, 380, 390],
                "oracle_rank": [400, 500, 600, 700, 800, 900],
            }
        )
    )["6"]
    assert row["impper_rank"]["p_fewer_updates_than_per_rank"]["p"] == pytest.approx(1.0)
    assert row["impper_rank"]["p_fewer_updates_than_per_rank"]["ci"] == pytest.approx([1.0, 1.0])
    assert row["oracle_rank"]["p_fewer_updates_than_per_rank"]["p"] == pytest.approx(0.5)
    assert row["per_rank"]["p_fewer_updates_than_uniform"]["p"] == pytest.approx(0.0)
    assert row["rank_verdict"] == {
        "correction": "helps",
        "oracle": "does not beat per_rank: nothing was there to correct",
    }


def test_rank_verdict_needs_both_the_iqm_and_the_probability(study):
    def row(impper_iqm, impper_ci, oracle_ci):
        return {
            "per_rank": {"iqm_log2_updates": 10.0},
            "impper_rank": {
                "iqm_log2_updates": impper_iqm,
                "p_fewer_updates_than_per_rank": {"ci": impper_ci},
            },
            "oracle_rank": {"iqm_log2_updates": 9.0, "p_fewer_updates_than_per_rank": {"ci": oracle_ci}},
        }

    assert study.rank_verdict(row(9.0, [0.6, 0.9], [0.55, 0.9])) == {
        "correction": "helps",
        "oracle": "beats per_rank",
    }
    assert (
        study.rank_verdict(row(9.0, [0.5, 0.9], [0.5, 0.9]))["correction"] == "does not help"
    )  # 0.5 in the CI
    assert study.rank_verdict(row(11.0, [0.6, 0.9], [0.6, 0.9]))["correction"] == "does not help"  # IQM above


def _exact_ranks(keys):
    ranks = np.empty(keys.size, dtype=np.int64)
    ranks[np.argsort(-keys, kind="stable")] = np.arange(1, keys.size + 1)
    return ranks


@pytest.mark.parametrize("scheme", ["per_rank_exact", "per_rank"])
def test_exact_order_scheme_resorts_after_every_update(study, scheme, tmp_path):
    # docs/results.md section 9f: per_rank_exact re-sorts after every step's priority update (one
    # more at the memory's fill), so every draw sees the exact order of the stored errors; the lazy
    # per_rank (resort_after 1, 126 items, 8 writes a step) re-sorts only at the fill in 12 steps.
    from torchrl_impper.envs import blind_cliffwalk_memory
    from torchrl_impper.trainers.run import Run

    cfg, overrides = study.config(scheme, 6, 0, [])
    assert overrides[2] == "replay=per_rank"
    trainer = Run(cfg, tmp_path)
    try:
        sampler = trainer.replay.sampler
        resorts, exact_at_draw = [], []
        resort, sample = sampler.resort, sampler.sample

        def counted_resort():
            resorts.append(1)
            resort()

        def checked_sample(storage, batch_size):
            exact_at_draw.append(bool(np.array_equal(sampler.ranks(), _exact_ranks(sampler.stored_keys()))))
            return sample(storage, batch_size)

        sampler.resort, sampler.sample = counted_resort, checked_sample
        trainer.replay.extend(blind_cliffwalk_memory(6, seed=0))
        steps = 12
        for _ in range(steps):
            trainer.train_step()
    finally:
        trainer.close()
    assert len(exact_at_draw) == steps
    if scheme == "per_rank_exact":
        assert len(resorts) == steps + 1
        assert all(exact_at_draw)
    else:
        assert len(resorts) == 1
        assert not all(exact_at_draw)  # the lazy ranks lag the stored errors


def test_gap_split_and_exact_order_verdict_from_the_rule(study):
    # I(per_rank) = 10, I(oracle) = 8 (G = 2): the exact order at 8.5 closes E = 1.5, f = 0.75,
    # D = 0.5; identical runs within each scheme make every resample the point (CIs degenerate).
    lazy, exact, oracle = np.full(10, 10.0), np.full(10, 8.5), np.full(10, 8.0)
    split = study.gap_split(lazy, exact, oracle, reps=200)
    assert split["gap"]["value"] == pytest.approx(2.0)
    assert split["fraction"]["value"] == pytest.approx(0.75)
    assert split["d"]["ci"] == pytest.approx([0.5, 0.5])
    assert split["resamples_gap_not_positive"] == 0

    def row(d_ci, exact_iqm, exact_p_ci, oracle_p_ci):
        return {
            "gap_split": {"d": {"ci": d_ci}},
            "per_rank": {"iqm_log2_updates": 10.0},
            "per_rank_exact": {
                "iqm_log2_updates": exact_iqm,
                "p_fewer_updates_than_per_rank": {"ci": exact_p_ci},
            },
            "oracle_rank": {"p_fewer_updates_than_per_rank_exact": {"ci": oracle_p_ci}},
        }

    assert study.exact_order_verdict(row([0.1, 0.9], 9.0, [0.6, 0.9], [0.55, 1.0])) == {
        "half_the_gap": "closes at least half",
        "exact_vs_lazy": "exact order beats lazy",
        "stale_errors": "the oracle still beats exact order",
    }
    assert study.exact_order_verdict(row([-0.9, -0.1], 9.0, [0.5, 0.9], [0.5, 1.0])) == {
        "half_the_gap": "closes less than half",
        "exact_vs_lazy": "not detected",  # 0.5 in the CI
        "stale_errors": "not detected",
    }
    assert study.exact_order_verdict(row([-0.1, 0.1], 11.0, [0.6, 0.9], [0.6, 1.0]))["half_the_gap"] == (
        "half: not detected"
    )
    assert study.exact_order_verdict(row([-0.1, 0.1], 11.0, [0.6, 0.9], [0.6, 1.0]))["exact_vs_lazy"] == (
        "not detected"
    )  # IQM above per_rank's


def test_summary_splits_the_gap_and_reuse_copies_missing_runs(study, tmp_path):
    runs = _runs(
        {
            "per_rank": [800, 900, 1000, 1100, 1200, 1300],
            "per_rank_exact": [300, 350, 400, 450, 500, 550],
            "oracle_rank": [100, 120, 140, 160, 180, 200],
        }
    )
    row = study.summary(runs)["6"]
    assert row["per_rank_exact"]["p_fewer_updates_than_per_rank"]["p"] == pytest.approx(1.0)
    assert row["oracle_rank"]["p_fewer_updates_than_per_rank_exact"]["p"] == pytest.approx(1.0)
    assert 0 < row["gap_split"]["fraction"]["value"] < 1
    assert row["exact_order_verdict"]["exact_vs_lazy"] == "exact order beats lazy"

    source = tmp_path / "other.json"
    source.write_text(json.dumps({"runs": runs, "environment": {"commit": "abc1234"}}))
    results = {"runs": [r for r in runs if r["scheme"] == "per_rank" and r["seed"] == 0]}
    copied = study.reuse(results, source, ["per_rank", "oracle_rank"], [6], [0, 1])
    assert copied == 3  # per_rank seed 1, oracle_rank seeds 0 and 1; per_rank seed 0 was there
    assert sorted((r["scheme"], r["seed"]) for r in results["runs"]) == [
        ("oracle_rank", 0),
        ("oracle_rank", 1),
        ("per_rank", 0),
        ("per_rank", 1),
    ]
    assert all(r["reused_from"]["commit"] == "abc1234" for r in results["runs"][1:])


def test_laber_rank_and_schaul_verdicts_from_the_rule(study):
    # docs/results.md section 9h's rule on hand-made rows: D's CI for the half; 9c's rule (IQM
    # below and P's CI above 0.5) for each "beats"; P's CI alone for the oracle.
    def scheme(iqm, **p_ci):
        return {
            "iqm_log2_updates": iqm,
            **{f"p_fewer_updates_than_{b}": {"ci": ci} for b, ci in p_ci.items()},
        }

    row = {
        "gap_split_laber_rank": {"d": {"ci": [0.1, 0.8]}},
        "gap_split_laber_rank_nowrite": {"d": {"ci": [-0.8, 0.1]}},
        "per_rank": scheme(10.0),
        "per_rank_exact": scheme(9.8),
        "laber_rank_nowrite": scheme(9.9),
        "laber_rank": scheme(
            9.0, per_rank=[0.6, 0.9], per_rank_exact=[0.5, 0.9], laber_rank_nowrite=[0.7, 1.0]
        ),
        "oracle_rank": scheme(8.5, laber_rank=[0.4, 0.8]),
    }
    assert study.laber_rank_verdict(row) == {
        "half_the_gap": "closes at least half",
        "half_the_gap_nowrite": "half: not detected",
        "vs_per_rank": "beats per_rank",
        "vs_exact_order": "not detected",  # 0.5 in the CI
        "refresh": "the refresh helps",
        "oracle": "not detected",
    }
    row["laber_rank"]["iqm_log2_updates"] = 10.5  # above per_rank's: no "beats", whatever P says
    assert study.laber_rank_verdict(row)["vs_per_rank"] == "not detected"

    def schaul(iqm, ci):
        return {
            "per_rank": scheme(10.0),
            "per_rank_schaul": scheme(iqm, per_rank=ci),
            "oracle_rank": scheme(8.0, per_rank_schaul=[0.7, 1.0]),
        }

    assert study.schaul_verdict(schaul(9.0, [0.6, 0.9])) == {
        "settings": "Schaul et al.'s settings need fewer updates",
        "oracle": "the oracle still beats it",
    }
    assert (
        study.schaul_verdict(schaul(11.0, [0.1, 0.4]))["settings"]
        == "Schaul et al.'s settings need more updates"
    )
    assert study.schaul_verdict(schaul(11.0, [0.3, 0.6]))["settings"] == "no difference detected"


@pytest.mark.parametrize(
    ("scheme", "write", "alpha", "beta"),
    [
        ("laber_rank", True, 0.6, 0.4),
        ("laber_rank_nowrite", False, 0.6, 0.4),
        ("per_rank_schaul", None, 0.7, 0.5),
    ],
)
def test_section_9h_schemes_build_as_designed(study, scheme, write, alpha, beta, tmp_path):
    # the study's trainer, 5 steps on the n = 6 memory: the sampler and its settings as 9h says
    # (beta is not annealed: experiment=blind_cliffwalk sets beta_end to beta)
    from torchrl_impper import RankLaBERSampler
    from torchrl_impper.envs import blind_cliffwalk_memory
    from torchrl_impper.trainers.run import Run

    cfg, _ = study.config(scheme, 6, 0, [])
    trainer = Run(cfg, tmp_path)
    try:
        sampler = trainer.replay.sampler
        trainer.replay.extend(blind_cliffwalk_memory(6, seed=0))
        keys = sampler.stored_keys()
        for _ in range(5):
            trainer.train_step()
        assert (sampler.alpha, sampler.beta) == pytest.approx((alpha, beta))
        if write is None:
            assert type(sampler).__name__ == "RankBasedSampler"
        else:
            assert isinstance(sampler, RankLaBERSampler) and sampler.write_candidates is write
            assert sampler.factor == 4
            # 5 steps write 5 x 8 kept items; with the candidates, up to 5 x 40 slots change
            changed = int((sampler.stored_keys() != keys).sum())
            assert (changed > 40) is write
    finally:
        trainer.close()
