"""The tensor sum tree and PER on it, against the definitions and against TorchRL's C++ tree."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import chisquare
from tensordict import TensorDict
from torchrl._torchrl import SumSegmentTreeFp64
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_impper import TensorPrioritizedSampler, TensorSumTree
from torchrl_impper.replay.sum_tree import compiled, find_leaves, write_leaf, write_leaves
from torchrl_impper.replay.tensor_sampler import draw, write_priorities, write_then_draw

F64 = torch.float64


def random_leaves(rng: np.random.Generator, n: int, zeros: float = 0.2) -> np.ndarray:
    values = rng.gamma(0.5, 1.0, n)
    values[rng.random(n) < zeros] = 0.0
    values[0] = max(values[0], 0.1)  # one written leaf at least
    return values


def filled_tree(values: np.ndarray) -> TensorSumTree:
    tree = TensorSumTree(len(values))
    written = np.flatnonzero(values)
    tree.write(torch.from_numpy(written), torch.from_numpy(values[written]))
    return tree


def buffer(capacity: int, sampler: TensorPrioritizedSampler, seed: int = 0, batch: int = 16):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity),
        sampler=sampler,
        batch_size=batch,
        generator=torch.Generator().manual_seed(seed),
    )


def filled_buffer(priorities: np.ndarray, alpha: float = 0.6, beta: float = 0.4, **options):
    n = len(priorities)
    rb = buffer(n, TensorPrioritizedSampler(n, alpha, beta, **options))
    rb.extend(TensorDict(obs=torch.arange(n, dtype=torch.float32), batch_size=[n]))
    rb.update_priority(torch.arange(n), torch.from_numpy(priorities))
    return rb


# ----------------------------------------------------------------------------- the tree
@pytest.mark.parametrize("n", [1, 2, 7, 64, 1000])
def test_find_is_the_inverse_cdf(n):
    """Leaf i for a mass u with cumsum[i-1] < u <= cumsum[i], on the leaves' own prefix sums."""
    rng = np.random.default_rng(n)
    values = random_leaves(rng, n)
    tree = filled_tree(values)
    total = tree.total()
    assert total == pytest.approx(math.fsum(values), rel=1e-12)
    mass = np.concatenate([rng.uniform(0, total, 2000), np.cumsum(values)[values > 0][:-1]])
    found = tree.find(torch.from_numpy(mass)).numpy()
    expected = np.searchsorted(np.cumsum(values), mass, side="left")  # first i with cumsum >= u
    # where a prefix sum sits within rounding of u, the tree's order of additions decides
    close = np.abs(np.cumsum(values)[np.minimum(expected, n - 1)] - mass) < 1e-9 * total
    assert np.array_equal(found[~close], expected[~close])
    assert (values[found] > 0).all()  # never an unwritten leaf, the rounded cases included


def test_find_matches_torchrls_sum_tree():
    """For the same prefix-sum queries, the leaves TorchRL's SumSegmentTree finds (where it finds
    a written one; it can land on an empty leaf by rounding, which TorchRL then repairs)."""
    rng = np.random.default_rng(1)
    n = 5000
    values = random_leaves(rng, n)
    theirs = SumSegmentTreeFp64(n)
    theirs[np.arange(n)] = values
    mass = rng.uniform(0, theirs.query(0, n), 20_000)
    expected = np.minimum(np.asarray(theirs.scan_lower_bound(mass)), n - 1)
    found = filled_tree(values).find(torch.from_numpy(mass)).numpy()
    comparable = values[expected] > 0
    assert comparable.mean() > 0.99
    assert np.array_equal(found[comparable], expected[comparable])


def test_writes_keep_every_node_the_sum_and_min_of_its_children():
    rng = np.random.default_rng(2)
    n = 300
    tree, last = TensorSumTree(n), {}
    for _ in range(40):
        slots = rng.integers(0, n, 32)  # duplicates within a write on purpose
        values = rng.gamma(1.0, 1.0, 32)
        tree.write(torch.from_numpy(slots), torch.from_numpy(values))
        last.update(zip(slots.tolist(), values.tolist(), strict=True))  # sequential: later wins
    leaves = np.zeros(n)
    leaves[list(last)] = list(last.values())
    np.testing.assert_array_equal(tree.leaves.numpy(), leaves)
    sums, mins, first = tree.sums.numpy(), tree.mins.numpy(), 1 << tree.depth
    inner = np.arange(1, first)
    np.testing.assert_array_equal(sums[inner], sums[2 * inner] + sums[2 * inner + 1])
    np.testing.assert_array_equal(mins[inner], np.minimum(mins[2 * inner], mins[2 * inner + 1]))
    assert tree.minimum() == leaves[leaves > 0].min()
    assert tree.total() == pytest.approx(math.fsum(leaves), rel=1e-12)


@pytest.mark.parametrize("n", [1, 2, 5, 300])
def test_a_one_leaf_write_is_the_kernels_bit_for_bit(n):
    """write_leaf (a collector's one new item a frame, NumPy steps on the CPU tree) leaves both
    trees as write_leaves does, node for node, over a sequence of writes into a filled tree."""
    rng = np.random.default_rng(3)
    ours, theirs = TensorSumTree(n), TensorSumTree(n)
    start = rng.gamma(1.0, 1.0, n)
    for tree in (ours, theirs):
        tree.write(torch.arange(n), torch.from_numpy(start))
    for _ in range(60):
        slot, value = int(rng.integers(0, n)), float(rng.gamma(1.0, 1.0))
        write_leaf(ours.sums, ours.mins, slot, value, ours.depth)
        theirs.write(torch.tensor([slot]), torch.tensor([value], dtype=torch.float64))
        assert torch.equal(ours.sums, theirs.sums) and torch.equal(ours.mins, theirs.mins)


def test_a_write_of_a_whole_memory_at_once():
    """A collector's batch, or a refill of every slot, in one write: duplicates resolved by a sort,
    not a batch-by-batch table (200,000 slots would need 320 GB for that)."""
    rng = np.random.default_rng(7)
    n = 100_000
    slots = np.concatenate([np.arange(n), rng.integers(0, n, n)])  # every slot, then repeats
    values = rng.gamma(1.0, 1.0, 2 * n)
    tree = TensorSumTree(n)
    tree.write(torch.from_numpy(slots), torch.from_numpy(values))
    unique, first_from_end = np.unique(slots[::-1], return_index=True)
    leaves = np.zeros(n)
    leaves[unique] = values[len(slots) - 1 - first_from_end]  # each slot's last value
    np.testing.assert_array_equal(tree.leaves.numpy(), leaves)
    assert tree.total() == pytest.approx(math.fsum(leaves), rel=1e-12)


def test_state_round_trip_rebuilds_the_same_tree_and_refuses_another_capacity():
    tree = filled_tree(random_leaves(np.random.default_rng(3), 100))
    copy = TensorSumTree(100)
    copy.load_state_dict(tree.state_dict())
    assert torch.equal(copy.sums, tree.sums) and torch.equal(copy.mins, tree.mins)
    other = TensorSumTree(99)
    before = other.sums.clone()
    with pytest.raises(ValueError, match="holds \\(100,\\) leaves, this one 99"):
        other.load_state_dict(tree.state_dict())
    assert torch.equal(other.sums, before)


def test_kernels_take_plain_tensors():
    """The kernels run on bare tensors, as a compiled step calls them."""
    sums, mins = torch.zeros(16, dtype=F64), torch.full((16,), math.inf, dtype=F64)
    write_leaves(sums, mins, torch.tensor([1, 6]), torch.tensor([1.0, 3.0], dtype=F64), 3)
    assert find_leaves(sums, torch.tensor([0.5, 1.5, 3.9], dtype=F64), 3).tolist() == [1, 6, 6]


# ----------------------------------------------------------------------------- the sampler
def test_draws_follow_pers_law_and_weights():
    """Chi-square of the draws against P(j) = (p_j + eps)^alpha / sum_i (p_i + eps)^alpha, and
    priority_weight = (P(j) / min_i P(i))^-beta, both computed here from the definition."""
    rng = np.random.default_rng(4)
    priorities = rng.gamma(0.7, 1.0, 40)
    priorities[3] = 0.0  # eps keeps it drawable
    alpha, beta, eps = 0.6, 0.4, 1e-8
    rb = filled_buffer(priorities, alpha, beta)
    law = (priorities + eps) ** alpha
    law /= law.sum()
    counts = np.zeros(40)
    for _ in range(400):
        batch = rb.sample()
        slots = batch["index"].numpy()
        np.add.at(counts, slots, 1)
        expected_weight = (law[slots] / law.min()) ** -beta
        np.testing.assert_allclose(batch["priority_weight"].numpy(), expected_weight, rtol=1e-6)
    assert chisquare(counts, law * counts.sum()).pvalue > 1e-3


def test_new_items_get_the_running_max_priority():
    n = 10
    sampler = TensorPrioritizedSampler(n, 1.0, 0.4)
    rb = buffer(n, sampler)
    rb.extend(TensorDict(obs=torch.zeros(3), batch_size=[3]))
    assert sampler.tree.leaves[:3].tolist() == pytest.approx([1.0 + 1e-8] * 3)  # 1 before any write
    rb.update_priority(torch.tensor([0, 1]), torch.tensor([0.5, 3.0]))
    rb.extend(TensorDict(obs=torch.zeros(2), batch_size=[2]))
    assert sampler.tree.leaves[3:5].tolist() == pytest.approx([3.0 + 1e-8] * 2)
    assert sampler.default_priority == 3.0


def test_priorities_come_back_through_update_tensordict_priority():
    """TorchRL's own path: sample, write ``td_error``, ``update_tensordict_priority``."""
    n = 50
    rb = filled_buffer(np.ones(n), alpha=1.0, beta=1.0)
    batch = rb.sample()
    batch["td_error"] = torch.full((16,), 7.0)
    rb.update_tensordict_priority(batch)
    leaves = rb.sampler.tree.leaves.numpy()
    assert set(np.flatnonzero(leaves > 2)) == set(batch["index"].tolist())
    np.testing.assert_allclose(leaves[batch["index"].numpy()], 7.0 + 1e-8)


@pytest.mark.parametrize(
    ("index", "priority", "message"),
    [
        (torch.tensor([0, 50]), torch.tensor([1.0, 1.0]), "index 50 is out of range"),
        (torch.tensor([-1]), torch.tensor([1.0]), "index -1 is out of range"),
        (torch.tensor([0.0, 1.0]), torch.tensor([1.0, 1.0]), "integer tensor"),
        (torch.tensor([[0, 1]]), torch.tensor([1.0, 1.0]), "integer tensor"),
        (torch.tensor([0, 1]), torch.tensor([1.0, float("nan")]), "finite and >= 0"),
        (torch.tensor([0, 1]), torch.tensor([1.0, -2.0]), "finite and >= 0"),
        (torch.tensor([0, 1, 2]), torch.tensor([1.0, 2.0]), "2 elements for 3 indices"),
    ],
)
def test_a_refused_update_changes_nothing(index, priority, message):
    rb = filled_buffer(np.arange(1.0, 41.0))
    sampler = rb.sampler
    before = (sampler.tree.sums.clone(), sampler.tree.mins.clone(), sampler.default_priority)
    with pytest.raises(ValueError, match=message):
        rb.update_priority(index, priority)
    assert torch.equal(sampler.tree.sums, before[0]) and torch.equal(sampler.tree.mins, before[1])
    assert sampler.default_priority == before[2]
    rb.update_priority(torch.tensor([0]), torch.tensor([100.0]))  # the next valid call works
    assert sampler.default_priority == 100.0


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"alpha": float("nan")}, "alpha"),
        ({"beta": 1.5}, "beta"),
        ({"eps": 0.0}, "eps"),
        ({"max_capacity": 0}, "max_capacity"),
    ],
)
def test_bad_arguments_are_refused(options, message):
    arguments = {"max_capacity": 10, "alpha": 0.6, "beta": 0.4} | options
    with pytest.raises(ValueError, match=message):
        TensorPrioritizedSampler(**arguments)


def test_an_empty_memory_is_refused():
    rb = buffer(10, TensorPrioritizedSampler(10, 0.6, 0.4))
    with pytest.raises(RuntimeError, match="empty"):
        rb.sample()


def test_state_dict_resumes_the_same_draws(tmp_path):
    """A sampler loaded from a saved state (plain data: ``weights_only=True``) and the same
    generator state draws what the original draws."""
    priorities = np.random.default_rng(5).gamma(1.0, 1.0, 64)
    rb = filled_buffer(priorities)
    rb.sample()
    torch.save(rb.sampler.state_dict(), tmp_path / "state.pt")
    generator_state = rb._rng.get_state()
    after = [rb.sample()["index"] for _ in range(5)]
    copy = filled_buffer(np.ones(64))
    copy.sampler.load_state_dict(torch.load(tmp_path / "state.pt", weights_only=True))
    copy._rng.set_state(generator_state)
    assert all(torch.equal(copy.sample()["index"], expected) for expected in after)
    rb.sampler.dumps(tmp_path / "dumped")
    loaded = TensorPrioritizedSampler(64, 0.6, 0.4)
    loaded.loads(tmp_path / "dumped")
    assert torch.equal(loaded.tree.sums, rb.sampler.tree.sums)
    assert loaded.default_priority == rb.sampler.default_priority


def test_alpha_change_retransforms_the_stored_values():
    priorities = np.array([0.5, 2.0, 4.0])
    rb = filled_buffer(priorities, alpha=0.5)
    rb.sampler.alpha = 1.0
    np.testing.assert_allclose(rb.sampler.tree.leaves.numpy(), priorities + 1e-8, rtol=1e-12)
    assert rb.sampler.tree.total() == pytest.approx((priorities + 1e-8).sum(), rel=1e-12)


def test_beta_annealing_reaches_the_draw():
    rb = filled_buffer(np.array([1.0, 4.0]), alpha=1.0, beta=0.0)
    assert (rb.sample()["priority_weight"] == 1).all()
    rb.sampler.beta = 1.0
    batch = rb.sample()
    expected = torch.where(batch["index"] == 0, 1.0, 1.0 / 4.0)
    torch.testing.assert_close(batch["priority_weight"], expected, rtol=1e-6, atol=0)
    with pytest.raises(ValueError, match="beta"):
        rb.sampler.beta = 2.0
    assert rb.sampler.beta == 1.0


@pytest.mark.slow
def test_compiled_kernels_write_and_draw_as_the_eager_ones():
    """``compile=True`` runs the same arithmetic: the same trees after the same writes and the
    same draws for the same generator."""
    rng = np.random.default_rng(6)
    priorities = rng.gamma(1.0, 1.0, 500)
    eager, fused = filled_buffer(priorities), filled_buffer(priorities, compile=True)
    for _ in range(20):
        a, b = eager.sample(), fused.sample()
        assert torch.equal(a["index"], b["index"])
        torch.testing.assert_close(a["priority_weight"], b["priority_weight"])
        td = torch.from_numpy(rng.gamma(1.0, 1.0, 16))
        eager.update_priority(a["index"], td)
        fused.update_priority(b["index"], td)
    torch.testing.assert_close(eager.sampler.tree.sums, fused.sampler.tree.sums, rtol=1e-12, atol=0)
    assert torch.equal(eager.sampler.tree.mins, fused.sampler.tree.mins)


@pytest.mark.parametrize("compile", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_one_step_kernel_is_the_write_then_the_draw(compile):
    """``write_then_draw`` leaves the tree as ``write_priorities`` does, draws what ``draw`` draws
    from that tree, and gathers each column's rows of the drawn slots."""
    rng = np.random.default_rng(8)
    n, batch = 300, 16
    values = torch.from_numpy(rng.gamma(1.0, 1.0, n))
    columns = (torch.randn(n, 4), torch.arange(n), torch.rand(n, 1) > 0.5)
    fused, apart = TensorSumTree(n), TensorSumTree(n)
    for tree in (fused, apart):
        tree.write(torch.arange(n), values)
    step = compiled(write_then_draw) if compile else write_then_draw
    beta = torch.tensor(0.4, dtype=F64)
    for _ in range(5):
        slot = torch.from_numpy(rng.integers(0, n, batch))
        priority = torch.from_numpy(rng.gamma(1.0, 1.0, batch))
        uniform = torch.from_numpy(rng.random(batch))
        drawn, weight, rows = step(
            fused.sums, fused.mins, slot, priority, uniform, beta, 1e-8, 0.6, fused.depth, columns
        )
        write_priorities(apart.sums, apart.mins, slot, priority, 1e-8, 0.6, apart.depth)
        expected, expected_weight = draw(apart.sums, apart.mins, uniform, beta, apart.depth)
        assert torch.equal(drawn, expected)
        torch.testing.assert_close(weight, expected_weight)
        torch.testing.assert_close(fused.sums, apart.sums, rtol=1e-12, atol=0)
        assert all(torch.equal(row, column[expected]) for row, column in zip(rows, columns, strict=True))
